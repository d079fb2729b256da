"""The real-image place benchmark: the yardstick that decides which attribute model ships.

Run: ``.venv/bin/python benchmarks/bench_places.py`` (``--model FILE`` adds a model, ``--vpr DIR``
adds a VPR dataset, ``--trials``, ``--seed``, ``--json OUT``, ``--work DIR``, ``--methods``
with groups such as ``paper,codes``: the equal-bytes codes beside the paper's methods).

For every shipped model and every ``--model`` file, each set below is converted with
``relattr-viz convert`` (the convert stage, database first, queries with ``--grid-from`` the
database) and localized with the paper's protocol (8 classes, N = 8 prototypes, ``--trials``
trials, one seed for all), every place in a grid cell of its own:

- ``webcams``: ``../shared/data/webcams-daynight``, 17 real fixed outdoor webcams, day frames as
  the database and night (or dusk) frames as the queries, laid out here as a VPR folder with one
  made-up position per camera, 100 m apart;
- ``essex3in1`` and ``sped``: ``../shared/data/vpr-pairs-lowres/*``, VPR folders as they are
  (places 100 m apart; one reference and one query each, small images);
- ``sample``: the built-in sample campus (``relattr-viz demo``'s sessions, seed 0, 400 frames
  each), on the paper's NCLT grid;
- each ``--vpr DIR``: a VPR dataset (``DIR/images/test/{database,queries}``) on its default grid.

It prints, per set, mAP +- std over trials, chance and R@1 of the paper's methods (``brs``,
``rrs``), their per-image twins, and the full-feature nearest neighbour; then, per set, the
whole-database (VPR) protocol on the same sessions (every query ranks the whole database,
positives within 25 m, ``--draws`` prototype draws): R@1 +- std over draws, R@5 and the median
error of every method of the run; then each model's describer throughput (preprocessing +
features + heads on 1232 x 1616 frames, CPU unless CUDA).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from relattr_viz.attributes.model import load_model, shipped_models
from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.grid import GridSpec
from relattr_viz.limits import available_cores
from relattr_viz.localization import ProtocolConfig
from relattr_viz.localization.config import WholeDatabaseConfig
from relattr_viz.localization.methods import METHOD_GROUPS
from relattr_viz.localization.wholedb import WholeDatabaseResults
from relattr_viz.sources.registry import open_source
from relattr_viz.sources.types import FrameSource, ReadOptions
from relattr_viz.sources.vpr.names import format_name
from relattr_viz.stages.convert import ConvertRequest, run_convert
from relattr_viz.stages.localize import LocalizeRequest, run_localize

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
METHODS = ("brs", "rrs", "brs-pointwise", "rrs-pointwise", "nn-feature", "chance")
SPACING = 100.0  # metres between made-up place positions


@dataclass(frozen=True)
class PlaceSet:
    name: str
    database: Path
    queries: Path
    one_cell_per_place: bool  # VPR sets: a grid of SPACING cells centred on the places
    nclt: bool = False  # the sample: NCLT layout (database and queries are session dates)
    root: Path | None = None


def _webcams_as_vpr(src: Path, work: Path) -> tuple[Path, Path]:
    """Day frames -> database, night frames -> queries; camera k at a made-up UTM position."""
    out = work / "webcams-vpr" / "images" / "test"
    cams = sorted(p for p in src.iterdir() if p.is_dir())
    if (out / "queries").is_dir() and len(list((out / "queries").iterdir())) > 0:
        return out / "database", out / "queries"
    for part, sub in (("database", "day"), ("queries", "night")):
        folder = out / part
        folder.mkdir(parents=True, exist_ok=True)
        for k, cam in enumerate(cams):
            east, north = 500000.0 + SPACING * (k % 5), 5700000.0 + SPACING * (k // 5)
            for j, img in enumerate(sorted((cam / sub).glob("*.jpg"))):
                name = format_name(east, north, 31, "U", pano_id=f"{cam.name}-{j}", note=cam.name)
                shutil.copyfile(img, folder / name)
    return out / "database", out / "queries"


def _place_sets(work: Path, extra: list[Path]) -> list[PlaceSet]:
    sets: list[PlaceSet] = []
    web = SHARED / "webcams-daynight"
    if web.is_dir():
        db, q = _webcams_as_vpr(web, work)
        sets.append(PlaceSet("webcams", db, q, True))
    for name in ("essex3in1", "sped"):
        root = SHARED / "vpr-pairs-lowres" / name / "images" / "test"
        if root.is_dir():
            sets.append(PlaceSet(name, root / "database", root / "queries", True))
    sample = _sample(work)
    sets.append(PlaceSet("sample", Path(sample[1]), Path(sample[2]), False, nclt=True, root=sample[0]))
    for d in extra:
        base = d / "images" / "test"
        sets.append(PlaceSet(d.name, base / "database", base / "queries", False))
    return sets


def _sample(work: Path) -> tuple[Path, str, str]:
    from relattr_viz.sample.generate import generate_sample

    root = work / "sample"
    done = root / "SAMPLE_DONE"
    if not done.exists():
        info = generate_sample(root, seed=0, frames_per_session=400, force=True, workers=available_cores())
        done.write_text(" ".join(s.date for s in info.sessions))
    dates = done.read_text().split()
    return root, dates[0], dates[1]


def _convert(source: FrameSource, out: Path, options: ConvertOptions, model: Path) -> None:
    """The convert stage, as ``relattr-viz convert --model MODEL --force`` runs it."""
    run_convert(ConvertRequest(source=source, out=out, options=options, model=model, force=True))


def _convert_pair(ps: PlaceSet, model: Path, work: Path) -> tuple[Path, Path]:
    out = work / "mcap" / model.stem / ps.name
    out.mkdir(parents=True, exist_ok=True)
    db_out, q_out = out / "database.mcap", out / "queries.mcap"
    if ps.nclt:
        assert ps.root is not None
        opts = ConvertOptions(scale=1.0)  # as the demo converts the sample
        for date, target in ((ps.database, db_out), (ps.queries, q_out)):
            source = open_source(ps.root, "nclt", session=str(date))
            _convert(source, target, opts, model)
        return db_out, q_out
    db_src = open_source(ps.database, "vpr")
    grid = None
    if ps.one_cell_per_place:
        e0, e1, n0, n1 = db_src.open(ReadOptions()).default_bounds
        half = SPACING / 2
        grid = GridSpec(bounds=(e0 - half, e1 + half, n0 - half, n1 + half), cell_size=SPACING)
    _convert(db_src, db_out, ConvertOptions(grid=grid), model)
    q_src = open_source(ps.queries, "vpr")
    _convert(q_src, q_out, ConvertOptions(grid_from=db_out), model)
    return db_out, q_out


def _describer_fps(model: Path, frames: list[np.ndarray[Any, Any]]) -> float:
    m = load_model(model)
    m.describe(frames[:8])
    t0 = time.perf_counter()
    m.describe(frames, batch_size=32)
    return len(frames) / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, action="append", default=[], help="another model file")
    ap.add_argument("--vpr", type=Path, action="append", default=[], help="another VPR dataset root")
    ap.add_argument("--only", action="append", default=[], help="evaluate only these models (names)")
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--draws", type=int, default=10, help="whole-database protocol: prototype draws")
    ap.add_argument("--work", type=Path, default=Path("bench-places-work"))
    ap.add_argument("--json", type=Path, default=None, help="write every figure here")
    ap.add_argument("--methods", default=",".join(METHODS), help="methods or groups (paper, codes, all)")
    ap.add_argument("--no-throughput", action="store_true", help="skip the describer throughput")
    ap.add_argument(
        "--write-cards",
        action="store_true",
        help="record each model's figures in its model card (<model>.card.json beside it)",
    )
    args = ap.parse_args()
    models = {n: p for n, p in shipped_models().items() if not args.only or n in args.only}
    models.update({p.stem: p for p in args.model})
    sets = _place_sets(args.work, args.vpr)
    methods = tuple(
        dict.fromkeys(
            n
            for m in args.methods.split(",")
            if m.strip()
            for n in METHOD_GROUPS.get(m.strip(), (m.strip(),))
        )
    )
    config = ProtocolConfig(trials=args.trials, seed=args.seed, methods=methods)
    print(
        f"place benchmark: {len(models)} models x {len(sets)} sets, {args.trials} trials of "
        f"{config.classes} classes, N = {config.prototypes}, seed {args.seed}; cores {os.cpu_count()}, "
        f"load {tuple(round(v, 2) for v in os.getloadavg())}"
    )
    figures: dict[str, dict[str, Any]] = {}
    for mname, mpath in models.items():
        figures[mname] = {}
        for ps in sets:
            t0 = time.perf_counter()
            db, q = _convert_pair(ps, mpath, args.work)
            request = LocalizeRequest(
                db, q, config, model=mpath, whole_database=WholeDatabaseConfig(args.draws)
            )
            run = run_localize(request).run
            s = run.results.summary
            keys = ("map_mean", "map_std", "chance_mean", "recall_at_1")
            figures[mname][ps.name] = {m: {k: round(float(s[m][k]), 4) for k in keys} for m in methods}
            for m in methods:
                figures[mname][ps.name][m]["bytes"] = int(s[m]["bytes_per_descriptor"])
            figures[mname][ps.name]["queries"] = len(run.queries.descriptors)
            if run.whole_database is not None:
                figures[mname][ps.name]["whole_database"] = _whole_figures(run.whole_database)
            print(f"  {mname} / {ps.name}: {time.perf_counter() - t0:.0f} s", flush=True)
    for ps in sets:
        print(f"\n{ps.name}: mAP +- std over {args.trials} trials (R@1), bytes per image")
        for mname in models:
            f = figures[mname][ps.name]
            print(f"  {mname}")
            for m in methods:
                v = f[m]
                print(
                    f"    {m:24s} {v['bytes']:>6d} B  {v['map_mean']:.3f} +- {v['map_std']:.3f}"
                    f" ({v['recall_at_1']:.2f})"
                )
    for ps in sets:
        _print_whole(ps.name, {mname: figures[mname][ps.name] for mname in models}, args.draws)
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (1616, 1232), dtype=np.uint8) for _ in range(64)]
    if not args.no_throughput:
        print("\ndescriber throughput, 64 frames of 1232 x 1616:")
    for mname, mpath in models.items() if not args.no_throughput else ():
        fps = _describer_fps(mpath, frames)
        figures[mname]["describer_frames_per_s"] = round(fps, 1)
        print(f"  {mname:28s} {fps:6.1f} frames/s")
    if args.json is not None:
        doc = {"trials": args.trials, "seed": args.seed, "methods": list(methods), "figures": figures}
        args.json.write_text(json.dumps(doc, indent=1) + "\n")
        print(f"wrote {args.json}")
    if args.write_cards:
        for mname, mpath in models.items():
            _write_card(mpath, figures[mname], args)


def _whole_figures(whole: WholeDatabaseResults) -> dict[str, Any]:
    """The whole-database figures of a run, per method of the run (whatever the table holds)."""
    keys = ("metric_recall_at_1", "metric_recall_at_5", "error_median_m")
    out: dict[str, Any] = {
        m: {
            **{k: _rounded(s["mean"][k]) for k in keys},
            "metric_recall_at_1_std": _rounded(s["std"]["metric_recall_at_1"]),
            "bytes": int(s["bytes_per_descriptor"]),
        }
        for m, s in whole.summary.items()
    }
    out["queries_kept"], out["queries_left_out"] = whole.n_kept, whole.n_left_out
    out["database_frames"] = whole.n_database
    return out


def _rounded(v: float) -> float | None:
    return None if v != v else round(float(v), 4)


def _print_whole(name: str, per_model: dict[str, dict[str, Any]], draws: int) -> None:
    """One table per set: the whole-database protocol, every method of the run as a column."""
    wholes = {m: f["whole_database"] for m, f in per_model.items() if "whole_database" in f}
    if not wholes:
        return
    first = next(iter(wholes.values()))
    methods = [m for m, v in first.items() if isinstance(v, dict)]
    print(
        f"\n{name}: whole database (VPR), R@1 +- std over {draws} draws (R@5; median error m); "
        f"{first['queries_kept']} queries ranked against {first['database_frames']} frames, "
        f"{first['queries_left_out']} left out"
    )
    print(f"  {'model':28s} " + " ".join(f"{m:>24s}" for m in methods))
    for mname, w in wholes.items():
        cells = []
        for m in methods:
            f = w[m]
            r1, sd, r5, med = (
                f[k]
                for k in (
                    "metric_recall_at_1",
                    "metric_recall_at_1_std",
                    "metric_recall_at_5",
                    "error_median_m",
                )
            )
            cells.append("-" if r1 is None else f"{r1:.3f}+-{sd or 0:.3f} ({r5:.2f}; {med or 0:.0f})")
        print(f"  {mname:28s} " + " ".join(f"{c:>24s}" for c in cells))


def _write_card(model: Path, figures: dict[str, Any], args: argparse.Namespace) -> None:
    """Put the model's place-benchmark figures into its card, beside the OSR accuracy."""
    from relattr_viz.atomic import atomic_write
    from relattr_viz.attributes.card import card_path

    card = card_path(model)
    if not card.is_file():
        print(f"no model card at {card}: figures not recorded")
        return
    doc = json.loads(card.read_text())
    doc["place_benchmark"] = {
        "command": f"python benchmarks/bench_places.py --trials {args.trials} --seed {args.seed}",
        "protocol": (
            f"{args.trials} trials of 8 classes, N = 8 prototypes, seed {args.seed}; mAP mean and "
            "std over trials, chance and R@1; webcams: day database, night queries; one cell per "
            "place except the sample (the paper's NCLT grid)"
        ),
        "sets": {k: v for k, v in figures.items() if k != "describer_frames_per_s"},
        "describer_frames_per_s": figures.get("describer_frames_per_s"),
    }
    with atomic_write(card, force=True) as fh:
        fh.write((json.dumps(doc, indent=2) + "\n").encode())
    print(f"recorded the figures in {card}")


if __name__ == "__main__":
    main()
