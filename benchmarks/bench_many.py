"""Many sessions on Ray against the same work done one command at a time, on generated sessions.

Three NCLT-layout sessions of real-size (1616 x 1232) Ladybug3 TIFFs. Timed as a user runs them,
each command a fresh process (Python start, model load and, for Ray, the local instance included):

- convert: ``relattr-viz convert-many ROOT --all`` on a local Ray instance against
  ``relattr-viz convert ROOT --session D --workers 2`` for each session, one after the other
  (the files are checked to be byte-identical);
- localize: ``relattr-viz localize-many`` over the 6 ordered pairs against 6 ``relattr-viz localize``.

Also timed in one process, without the fixed costs: the convert and localize stages called in a
loop against ``convert_many`` / ``localize_many`` on an already started local instance; and the
per-core rates that docs/scaling.md builds on (decoding a frame, describing a frame on 1 and 2
torch threads). Runs alternate (sequential, Ray, sequential, ...); each figure is a median.

    python benchmarks/bench_many.py [--frames 100] [--repeats 2] [--model FILE] [--no-descriptors]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

DATES = ("2012-01-08", "2012-02-04", "2012-03-31")
DAYS = (0, 27, 83)
EPOCH = "1767225600"


def grid_args(frames: int) -> list[str]:
    """Ten place classes along the drive (it covers 0.2 m a frame)."""
    return ["--grid-cells", "10x1", "--grid-bounds", f"-701,{-701 + 0.2 * frames:g},-5,5"]


def make_session(root: Path, date: str, day: int, frames: int) -> None:
    """Like bench_convert's session: a shifted noise picture per frame, driving east at 1 m/s."""
    cam = root / "images" / date / "lb3" / "Cam5"
    cam.mkdir(parents=True)
    (root / "ground_truth").mkdir(exist_ok=True)
    rng = np.random.default_rng(day)
    t0 = 1_325_980_800_000_000 + day * 86_400_000_000
    base = cv2.resize(rng.integers(0, 255, (77, 101, 3), dtype=np.uint8), (1616, 1232))
    for i in range(frames):
        img = np.roll(base, 8 * i, axis=1)
        cv2.imwrite(str(cam / f"{t0 + 1_000_000 + 200_000 * i}.tiff"), img, [cv2.IMWRITE_TIFF_COMPRESSION, 1])
    ut = np.arange(t0, t0 + 1_000_000 + 200_000 * frames + 1_000_000, 10_000)
    s = (ut - t0) / 1e6
    lines = [
        f"{u},{0.0:.6f},{-701 + 0.2 * frames * si / s[-1]:.6f},0,0,0,1.5708"
        for u, si in zip(ut, s, strict=True)
    ]
    (root / "ground_truth" / f"groundtruth_{date}.csv").write_text("\n".join(lines) + "\n")


def cli(*args: str | Path) -> float:
    """Seconds one ``relattr-viz`` command takes in a fresh process (it must succeed)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
    env["SOURCE_DATE_EPOCH"] = EPOCH
    t = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "relattr_viz.cli", *map(str, args)], env=env, capture_output=True, text=True
    )
    dt = time.perf_counter() - t
    if proc.returncode != 0:
        raise SystemExit(f"failed: relattr-viz {' '.join(map(str, args))}\n{proc.stdout}\n{proc.stderr}")
    return dt


def per_core_rates(root: Path, model: Path | None, frames: int = 24) -> dict[str, tuple[float, float]]:
    """Frames per second of decoding (read, decode, rotate, resize 0.5, JPEG; one core), of
    streaming a session's tarball (gzip and tar, six cameras, one kept), and of the describer
    (model inputs prepared; 1 and 2 torch threads): (per wall second, per CPU second of this
    process). On a shared machine the second is the per-core figure; the first depends on the load.
    """
    import tarfile

    import torch

    from relattr_viz.conversion.describer import load_describer
    from relattr_viz.features.preprocess import preprocess
    from relattr_viz.sources.nclt.images import iter_tarball

    def timed(fn: Callable[[], int]) -> tuple[float, float]:
        t, c = time.perf_counter(), time.process_time()
        n = fn()
        return n / (time.perf_counter() - t), n / (time.process_time() - c)

    files = sorted((root / "images" / DATES[0] / "lb3" / "Cam5").glob("*.tiff"))[:frames]
    uprights: list[np.ndarray] = []  # type: ignore[type-arg]

    def decode() -> int:
        for f in files:
            img = cv2.imdecode(np.frombuffer(f.read_bytes(), np.uint8), cv2.IMREAD_COLOR)
            img = cv2.rotate(img, cv2.ROTATE_90_CLOCKWISE)
            img = cv2.resize(img, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
            cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
            uprights.append(img)
        return len(files)

    out = {"decode (1 core)": timed(decode)}
    tar = root.parent / "six-cameras_lb3.tar.gz"
    with tarfile.open(tar, "w:gz") as tf:
        for f in files:
            for cam in range(6):
                tf.add(f, arcname=f"{DATES[0]}/lb3/Cam{cam}/{f.name}")
    mb = tar.stat().st_size / 1e6 / len(files)  # of six cameras' frames
    fps = timed(lambda: sum(1 for _ in iter_tarball(tar, 5)))
    out["tarball stream, MB/s of .tar.gz (1 core)"] = (fps[0] * mb, fps[1] * mb)
    tar.unlink()
    describer = load_describer(model)
    inputs = [preprocess(u, describer.input_size, describer.input_fit) for u in uprights]
    describer.describe_prepared(inputs[:4])  # warm up
    default_threads = torch.get_num_threads()
    for threads in (1, 2):
        torch.set_num_threads(threads)
        out[f"describer ({threads} torch thread(s))"] = timed(
            lambda: len(describer.describe_prepared(inputs)[0])
        )
    torch.set_num_threads(default_threads)
    return out


def in_process(
    root: Path, work: Path, model: Path | None, descriptors: bool, frames: int
) -> dict[str, float]:
    """Stage loops in this process against the Ray runners on a started local instance."""
    from relattr_viz.cluster.engine import ray_cluster
    from relattr_viz.cluster.plan import plan_jobs
    from relattr_viz.conversion.describer import load_describer
    from relattr_viz.conversion.options import ConvertOptions
    from relattr_viz.conversion.pipeline import convert_session
    from relattr_viz.grid import GridSpec
    from relattr_viz.runs.matrix import collect_mcaps, read_entries, resolve_pairs
    from relattr_viz.sources.nclt.session import locate_session
    from relattr_viz.stages.convert_many import convert_many
    from relattr_viz.stages.localize import LocalizeRequest, run_localize
    from relattr_viz.stages.localize_many import localize_many

    grid_opts = grid_args(frames)
    grid = GridSpec.parse(grid_opts[1], grid_opts[3], None)
    out: dict[str, float] = {}
    t = time.perf_counter()
    describer = load_describer(model) if descriptors else None
    for date in DATES:
        convert_session(
            locate_session(root, date),
            work / "seq" / f"{date}.mcap",
            ConvertOptions(workers=2, grid=grid),
            model=describer,
            force=True,
        )
    out["convert, 3 x convert_session (workers 2, model loaded once)"] = time.perf_counter() - t
    with ray_cluster() as cluster:
        t = time.perf_counter()
        convert_many(
            plan_jobs([root], [], True, work / "many"),
            cluster,
            ConvertOptions(grid=grid),
            descriptors=descriptors,
            model=model,
            force=True,
        )
        out["convert, convert_many (instance already up, actors started in it)"] = time.perf_counter() - t
        if descriptors:
            mcaps = collect_mcaps([work / "many"])
            t = time.perf_counter()
            for db in mcaps:
                for q in mcaps:
                    if db != q:
                        run_localize(LocalizeRequest(db, q, model=model))
            out["localize, 6 x run_localize()"] = time.perf_counter() - t
            t = time.perf_counter()
            entries = read_entries(mcaps)
            localize_many(entries, resolve_pairs(entries, []), model=model)
            out["localize, localize_many (instance already up)"] = time.perf_counter() - t
    out["frames"] = 3 * frames
    return out


def print_rates(rates: dict[str, tuple[float, float]]) -> None:
    if rates:
        print("\nrates (frames/s, or MB/s where named): per wall second, per CPU second of the process")
        for k, (wall, cpu) in rates.items():
            print(f"  {k:45s} {wall:8.2f} {cpu:8.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100, help="frames per session")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--model", type=Path, default=None, help="attribute model (default: shipped)")
    ap.add_argument("--no-descriptors", action="store_true", help="convert without the descriptor channel")
    ap.add_argument("--skip-in-process", action="store_true")
    ap.add_argument("--rates-only", action="store_true", help="only the per-core rates")
    args = ap.parse_args()
    descriptors = not args.no_descriptors
    model_args = (["--model", args.model] if args.model else []) if descriptors else ["--no-descriptors"]
    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        root, work = Path(tmp) / "nclt", Path(tmp) / "work"
        for date, day in zip(DATES, DAYS, strict=True):
            make_session(root, date, day, args.frames)
        rates = per_core_rates(root, args.model) if descriptors else {}
        if args.rates_only:
            print_rates(rates)
            return
        times: dict[str, list[float]] = {}
        for _ in range(args.repeats):
            command_round(root, work, model_args, grid_args(args.frames), descriptors, times)
        print_commands(times, args.frames, args.repeats, descriptors)
        if not args.skip_in_process:
            print_in_process(in_process(root, work / "ip", args.model, descriptors, args.frames), descriptors)
        print_rates(rates)
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


def command_round(
    root: Path,
    work: Path,
    model_args: list[str | Path],
    grid: list[str],
    descriptors: bool,
    times: dict[str, list[float]],
) -> None:
    """One round of the commands, each a fresh process; adds each one's seconds to ``times``."""
    t = 0.0
    for date in DATES:
        t += cli("convert", root, "--session", date, "--out", work / "seq" / f"{date}.mcap",
                 "--workers", "2", "--force", *model_args, *grid)  # fmt: skip
    times.setdefault("convert: 3 x `convert --workers 2`", []).append(t)
    t = cli("convert-many", root, "--all", "--out", work / "many", "--force", *model_args, *grid)
    times.setdefault("convert: `convert-many` (local Ray)", []).append(t)
    for date in DATES:
        same = (work / "seq" / f"{date}.mcap").read_bytes() == (work / "many" / f"{date}.mcap").read_bytes()
        if not same:
            raise SystemExit(f"{date}: convert-many and convert wrote different files")
    if not descriptors:
        return
    mcaps = sorted((work / "many").glob("*.mcap"))
    t = 0.0
    for db in mcaps:
        for q in mcaps:
            if db != q:
                t += cli("localize", db, q, "--out", work / f"{db.stem}-{q.stem}.json", "--force")
    times.setdefault("localize: 6 x `localize`", []).append(t)
    t = cli("localize-many", work / "many", "--out", work / "matrix.json", "--force")
    times.setdefault("localize: `localize-many` (local Ray)", []).append(t)


def print_commands(
    times: dict[str, list[float]], frames_per_session: int, repeats: int, descriptors: bool
) -> None:
    frames = 3 * frames_per_session
    on = "on" if descriptors else "off"
    print(
        f"\n3 sessions x {frames_per_session} frames of 1616 x 1232, descriptors {on}, {repeats} repeat(s),"
    )
    print("median seconds (each command a fresh process):")
    med = {k: statistics.median(v) for k, v in times.items()}
    for k, v in med.items():
        rate = f"  {frames / v:6.2f} frames/s" if k.startswith("convert") else ""
        print(f"  {k:45s} {v:7.1f} s{rate}")
    seq, many = med["convert: 3 x `convert --workers 2`"], med["convert: `convert-many` (local Ray)"]
    print(f"  convert-many throughput / sequential convert: {seq / many:.2f}x (goal >= 0.9x)")
    if descriptors:
        ls, lm = med["localize: 6 x `localize`"], med["localize: `localize-many` (local Ray)"]
        print(f"  localize-many / 6 sequential localize (speed-up): {ls / lm:.2f}x")


def print_in_process(ip: dict[str, float], descriptors: bool) -> None:
    print("\nin one process, fixed costs left out (seconds):")
    for k, v in ip.items():
        if k != "frames":
            print(f"  {k:70s} {v:7.1f} s")
    keys = list(ip)
    print(f"  convert ratio: {ip[keys[0]] / ip[keys[1]]:.2f}x")
    if descriptors:
        print(f"  localize ratio: {ip[keys[2]] / ip[keys[3]]:.2f}x")


if __name__ == "__main__":
    main()
