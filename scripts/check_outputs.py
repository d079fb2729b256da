"""Check that a refactor changed no output: run a small job with a reference commit and with the
working tree, and compare what each wrote.

    python scripts/check_outputs.py                 # against the commit before issue 12
    python scripts/check_outputs.py --ref main --frames 40 --trials 4

The job, run through the CLI both times: ``demo`` (sample, two converts, localize, results JSON,
recording), ``convert`` of one sample session without descriptors, ``localize`` of the demo's two
MCAPs with ``--results`` and ``--rrd``, ``train-attributes`` on a tiny synthetic OSR folder, and a
fine-tuning run through the library. Compared: the printed lines (less the wall-clock ones), the
results files less their ``created`` and ``wall_s``, the model files as header mapping and data
(safetensors writes its metadata keys in hash-map order, different in each process), the model cards less
``train_seconds`` and that file's ``sha256``, the MCAPs record by record with the metadata's
``created_utc`` left out (the only time-dependent field; the file sizes
must agree too), and the recordings with ``rerun rrd compare`` after compaction, unordered, without
the log clocks (a recording id, log times and the SDK's time-based chunking are fresh each run).
Both runs write under the same path, since paths are stored in the outputs.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
#: the last commit before the issue-12 refactor
DEFAULT_REF = "b483862"
_WALL_CLOCK = re.compile(r"( in [0-9.]+ s$|^done in [0-9]+ s$|elapsed)")


def _export(ref: str, dest: Path) -> Path:
    archive = dest / "ref.tar"
    subprocess.run(["git", "-C", str(ROOT), "archive", "-o", str(archive), ref], check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(dest / "src", filter="data")
    return dest / "src"


def _cli(src: Path, command: str) -> list[str]:
    """Run ``relattr-viz COMMAND`` (split on spaces: the paths here have none); its stdout lines."""
    args = command.split()
    env = dict(os.environ, PYTHONPATH=str(src), COLUMNS="160")
    done = subprocess.run(
        [sys.executable, "-m", "relattr_viz.cli", *args],
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        raise SystemExit(f"{src}: relattr-viz {' '.join(args)} failed:\n{done.stderr}")
    return [line for line in done.stdout.splitlines() if not _WALL_CLOCK.search(line)]


def run_job(src: Path, out: Path, frames: int, trials: int) -> list[str]:
    """Run the job with the package at ``src``; returns the printed lines."""
    demo = out / "demo"
    rrd = demo / "demo.rrd"
    lines = _cli(src, f"demo --out {demo} --recording {rrd} --frames {frames} --trials {trials} --workers 2")
    db, q = sorted(demo.glob("*.mcap"))
    plain = out / "plain.mcap"
    lines += _cli(
        src,
        f"convert {demo / 'sample'} --session {db.stem} --out {plain} "
        "--no-descriptors --gray --every 2 --workers 1",
    )
    lines += _cli(
        src,
        f"localize {db} {q} --trials {trials} --classes 4 --prototypes 4 --results {out / 'loc.json'} "
        f"--rrd {out / 'loc.rrd'} --show-method brs --show-trial 1 --workers 1",
    )
    osr = _osr_folder(out / "osr")
    lines += _cli(
        src,
        f"train-attributes --osr {osr} --out {out / 'm.safetensors'} --features gist --ranker linear "
        "--train-per-category 2 --augment-copies 1",
    )
    env = dict(os.environ, PYTHONPATH=str(src))
    finetune = [sys.executable, "-c", _FINETUNE, str(osr), str(out / "ft.safetensors")]
    subprocess.run(finetune, env=env, check=True)
    return [line.replace(str(out), "OUT") for line in lines]


#: fine-tuning and the settings the CLI does not expose, through the library
_FINETUNE = """
import sys
from pathlib import Path
from relattr_viz.attributes.train import TrainSettings, train_attributes
settings = TrainSettings(finetune_epochs=1, finetune_batch=8, linear_steps=20, linear_hidden=0,
                         context_steps=30, eval_sets=20, augment_copies=0)
train_attributes(Path(sys.argv[1]), "efficientnet-lite0", "context", Path(sys.argv[2]),
                 train_per_category=2, settings=settings)
"""


def _osr_folder(root: Path) -> Path:
    import cv2
    import numpy as np

    from relattr_viz.attributes.osr import OSR_CATEGORIES

    root.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for k, cat in enumerate(OSR_CATEGORIES):
        for i in range(4):
            img = np.clip(rng.normal(20 * k + 40, 20, (64, 64)), 0, 255).astype(np.uint8)
            (root / f"{cat}_{i}.jpg").write_bytes(cv2.imencode(".jpg", img)[1].tobytes())
    return root


def _mcap_records(path: Path) -> list[Any]:
    import json

    from mcap.reader import make_reader

    with path.open("rb") as fh:
        reader = make_reader(fh)
        out: list[Any] = [("header", reader.get_header().profile)]
        for record in reader.iter_metadata():
            meta = dict(record.metadata)
            if "created_utc" in meta:
                meta.pop("created_utc")
            for key, value in list(meta.items()):
                if value.startswith("{"):
                    parsed = json.loads(value)
                    if isinstance(parsed, dict):
                        parsed.pop("created_utc", None)
                    meta[key] = json.dumps(parsed, sort_keys=True)
            out.append(("metadata", record.name, sorted(meta.items())))
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            out.append(
                (
                    "message",
                    schema.name if schema else None,
                    channel.topic,
                    sorted(channel.metadata.items()),
                    message.log_time,
                    message.publish_time,
                    message.sequence,
                    message.data,
                )
            )
    return out


def _card(path: Path) -> Any:
    import json

    data = json.loads(path.read_text())
    data.pop("train_seconds", None)  # wall time
    data.pop("sha256", None)  # of the model file, whose header order varies (see _safetensors)
    return data


def _results(path: Path) -> Any:
    """A results file less what is fresh each run: when it ran and for how long (schema 2 on)."""
    import json

    data = json.loads(path.read_text())
    for key in ("created", "wall_s"):
        data.pop(key, None)
    return data


def _safetensors(path: Path) -> Any:
    """Header (as a mapping) and data of a safetensors file: the library writes the metadata
    keys in hash-map order, which differs from one process to the next."""
    import json
    import struct

    raw = path.read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    return json.loads(raw[8 : 8 + n]), raw[8 + n :]


def _compare_recordings(rerun: Path, a: Path, b: Path) -> subprocess.CompletedProcess[str]:
    """``rerun rrd compare`` of the two recordings compacted (the SDK batches chunks by time), in
    any order, without the log clocks."""
    compacted = []
    for path in (a, b):
        out = path.with_suffix(".optimized")
        with out.open("wb") as fh:
            subprocess.run(
                [str(rerun), "rrd", "optimize", str(path)], stdout=fh, stderr=subprocess.DEVNULL, check=True
            )
        compacted.append(str(out))
    ignore = ["--ignore-timeline", "log_time", "--ignore-timeline", "log_tick"]
    done = subprocess.run(
        [str(rerun), "rrd", "compare", "--unordered", *ignore, *compacted],
        capture_output=True,
        text=True,
        check=False,
    )
    for path in compacted:
        Path(path).unlink()
    return done


def compare(ref: Path, new: Path, rerun: Path) -> list[str]:
    """What differs between the outputs under ``ref`` and under ``new``."""
    problems: list[str] = []
    ref_files = sorted(p.relative_to(ref) for p in ref.rglob("*") if p.is_file())
    new_files = sorted(p.relative_to(new) for p in new.rglob("*") if p.is_file())
    if ref_files != new_files:
        problems.append(f"different files: {set(ref_files) ^ set(new_files)}")
    for rel in ref_files:
        a, b = ref / rel, new / rel
        if not b.exists():
            continue
        if rel.suffix == ".mcap":
            if a.stat().st_size != b.stat().st_size or _mcap_records(a) != _mcap_records(b):
                problems.append(f"{rel}: MCAP contents differ")
        elif rel.suffix == ".rrd":
            done = _compare_recordings(rerun, a, b)
            if done.returncode != 0:
                problems.append(f"{rel}: recordings differ: {done.stderr.strip()[-500:]}")
        elif rel.suffix == ".safetensors":
            if _safetensors(a) != _safetensors(b):
                problems.append(f"{rel}: model files differ")
        elif rel.name.endswith(".card.json"):
            if _card(a) != _card(b):
                problems.append(f"{rel}: model cards differ")
        elif rel.suffix == ".json":
            if _results(a) != _results(b):
                problems.append(f"{rel}: results files differ (beyond their run time)")
        elif a.read_bytes() != b.read_bytes():
            problems.append(f"{rel}: bytes differ")
    return problems


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ref", default=DEFAULT_REF, help="reference commit (default: %(default)s)")
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--trials", type=int, default=4)
    parser.add_argument("--keep", type=Path, help="keep both output folders here")
    args = parser.parse_args()
    rerun = Path(sys.executable).with_name("rerun")
    with tempfile.TemporaryDirectory() as tmp:
        base = args.keep or Path(tmp)
        base.mkdir(parents=True, exist_ok=True)
        src = _export(args.ref, Path(tmp))
        # both runs write under the same path (paths are stored in the outputs), then move aside
        work = base / "work"
        ref_lines = run_job(src, work, args.frames, args.trials)
        work.rename(base / "ref")
        new_lines = run_job(ROOT, work, args.frames, args.trials)
        work.rename(base / "new")
        problems = compare(base / "ref", base / "new", rerun)
        if ref_lines != new_lines:
            import difflib

            diff = "\n".join(difflib.unified_diff(ref_lines, new_lines, "ref", "new", lineterm=""))
            problems.append(f"printed lines differ:\n{diff}")
    for p in problems:
        print(f"DIFFERENT: {p}")
    if not problems:
        print(f"identical: outputs of {args.ref} and the working tree agree")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
