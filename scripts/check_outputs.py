"""Check that a refactor changed no output: run a small job with a reference commit and with the
working tree, and compare what each wrote.

    python scripts/check_outputs.py                 # against b2e5cec, the commit before issue 20
    python scripts/check_outputs.py --ref main --frames 40 --trials 4

The job, run through the CLI both times: ``demo`` (sample, two converts, localize, results JSON,
recording), ``convert`` of one sample session without descriptors, ``convert-many`` of both sample
sessions (with descriptors, every 4th frame) on a local Ray instance, ``localize`` of the demo's
two MCAPs with ``-o`` and ``--rrd``, ``localize-many`` of the same two MCAPs (both ordered pairs)
with ``-o`` and ``--rrd``, ``train-attributes`` on a tiny synthetic OSR folder, and a fine-tuning
run through the library. ``frontier`` is left out (slow). Flags that issue 20 renames
(``RENAMED``) are spelt the new way for a side whose CLI lists the new spelling, so the job runs
both before and after the rename; the job uses ``--gray`` and ``--max-gap`` on purpose.

How each side runs: in its own package folder with ``PYTHONPATH`` there (``python -m`` puts the
working folder first on ``sys.path``, so run elsewhere a side could import another copy), with a
fixed ``SOURCE_DATE_EPOCH`` (so the MCAPs' ``created_utc`` is the same and is compared), no
``RAY_*`` variables from outside, and Ray's local-only mode; before ``convert`` and
``convert-many`` read the demo's sample, its files get one fixed modification time, so the inputs
digest those MCAPs store (file names, sizes and times) is compared too. Both runs write under the
same path, since paths are stored in the outputs.

Compared: the printed lines (stdout; stderr holds progress bars and Ray's log), less the wall-clock
ones, and with convert-many's wall times (``in 1.0 s`` mid-line) masked, the rest of those lines
kept; the results files less their ``created`` and ``wall_s``, the matrix JSON less its ``seconds``
(wall time); in every results file the package's own folder (the shipped model's path) read as
``PKG``, since the two sides import the package from different folders, and the SHA-256 of an MCAP
the job wrote read as ``sha256 of REL`` (see the demo's MCAPs next); the MCAPs record by record
(the file sizes must agree too), where the demo's own two MCAPs have their inputs digest masked:
the demo converts the sample it has just written, so that digest holds fresh file times, and so
does the MCAPs' hash; the model files as header mapping and data (safetensors writes its metadata
keys in hash-map order, different in each process), the model cards less ``train_seconds`` and
that file's ``sha256``, and the recordings with ``rerun rrd compare`` after compaction, unordered,
without the log clocks (a recording id, log times and the SDK's time-based chunking are fresh each
run). Every other byte and field is compared as written, the matrix's ``command`` and the printed
Ray line (nodes, CPUs, describers and their torch threads) included: both sides run on the same
machine, and the local Ray instance is pinned to 2 CPUs.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
#: the last commit before the issue-20 refactor
DEFAULT_REF = "b2e5cec"
_WALL_CLOCK = re.compile(r"( in [0-9.]+ s$|^done in [0-9]+ s$|elapsed)")
#: a wall time inside a line that says more (convert-many's per-session and total lines)
_WALL_FIGURE = re.compile(r"(?<= in )[0-9]+\.[0-9] s\b")
#: flags issue 20 renames so that flag names equal option-field names: old -> new spelling
RENAMED = {"--gray": "--grayscale", "--max-gap": "--max-gap-s", "--undistort": "--undistort-map"}
#: the many-session commands start their own Ray instance: local-only (127.0.0.1), no usage stats
_RAY_ENV = {"RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0", "RAY_USAGE_STATS_ENABLED": "0"}
#: the creation time every command writes (reproducible-builds convention), and the sample's
#: file times before convert and convert-many read it (their outputs hold a digest of those)
_EPOCH = 1_700_000_000
#: the local Ray instance's CPUs, fixed so that the printed cluster line is the same on any machine
_RAY_CPUS = 2


def _export(ref: str, dest: Path) -> Path:
    archive = dest / "ref.tar"
    subprocess.run(["git", "-C", str(ROOT), "archive", "-o", str(archive), ref], check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(dest / "src", filter="data")
    return dest / "src"


def _env(src: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}  # no outside cluster or token
    return dict(env, **_RAY_ENV, PYTHONPATH=str(src), SOURCE_DATE_EPOCH=str(_EPOCH), COLUMNS="160")


def _run(src: Path, args: list[str], env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """``python ARGS`` with the package at ``src``, run in ``src``: ``python -m`` and ``-c`` put
    the working folder first on ``sys.path``, so run anywhere else it could import another copy."""
    return subprocess.run(
        [sys.executable, *args], env=env or _env(src), cwd=src, capture_output=True, text=True, check=False
    )


class _Cli:
    """``relattr-viz`` with the package at ``src``, spelling each flag the way that CLI does."""

    def __init__(self, src: Path) -> None:
        self.src = src
        self._help: dict[str, str] = {}
        self.renamed: set[str] = set()

    def _lists(self, command: str, flag: str) -> bool:
        """Whether ``relattr-viz COMMAND -h`` lists ``flag`` (as a whole flag, not a prefix)."""
        if command not in self._help:
            done = _run(
                self.src, ["-m", "relattr_viz.cli", command, "-h"], dict(_env(self.src), COLUMNS="200")
            )
            if done.returncode != 0:
                raise SystemExit(f"{self.src}: relattr-viz {command} -h failed:\n{done.stderr}")
            self._help[command] = done.stdout
        return re.search(rf"(?<![\w-]){re.escape(flag)}(?![\w-])", self._help[command]) is not None

    def spell(self, args: list[str]) -> list[str]:
        """``args`` with each renamed flag in its new spelling where this CLI has it."""
        out = []
        for arg in args:
            new = RENAMED.get(arg)
            if new is not None and self._lists(args[0], new):
                self.renamed.add(f"{arg} -> {new}")
                arg = new
            out.append(arg)
        return out

    def __call__(self, command: str) -> list[str]:
        """Run ``relattr-viz COMMAND`` (split on spaces: the paths here have none); its stdout lines."""
        args = self.spell(command.split())
        done = _run(self.src, ["-m", "relattr_viz.cli", *args])
        if done.returncode != 0:
            raise SystemExit(f"{self.src}: relattr-viz {' '.join(args)} failed:\n{done.stderr}")
        return [
            _WALL_FIGURE.sub("<t> s", line)
            for line in done.stdout.splitlines()
            if not _WALL_CLOCK.search(line)
        ]


def run_job(src: Path, out: Path, frames: int, trials: int) -> list[str]:
    """Run the job with the package at ``src``; returns the printed lines."""
    t0 = time.perf_counter()
    cli = _Cli(src)
    demo = out / "demo"
    rrd = demo / "demo.rrd"
    lines = cli(f"demo --out {demo} --rrd {rrd} --frames {frames} --trials {trials} --workers 2")
    db, q = sorted(demo.glob("*.mcap"))
    _settle(demo / "sample")
    plain = out / "plain.mcap"
    lines += cli(
        f"convert {demo / 'sample'} --session {db.stem} --out {plain} "
        "--no-descriptors --gray --every 2 --workers 1",
    )
    lines += cli(
        f"convert-many {demo / 'sample'} --all --out {out / 'many'} --every 4 --gray --max-gap 1.0 "
        f"--workers 1 --num-cpus {_RAY_CPUS}",
    )
    lines += cli(
        f"localize {db} {q} --trials {trials} --classes 4 --prototypes 4 -o {out / 'loc.json'} "
        f"--rrd {out / 'loc.rrd'} --show-method brs --show-trial 1 --workers 1",
    )
    lines += cli(
        f"localize-many {db} {q} --trials {trials} --classes 4 --prototypes 4 -o {out / 'matrix.json'} "
        f"--rrd {out / 'matrix.rrd'} --num-cpus {_RAY_CPUS}",
    )
    osr = _osr_folder(out / "osr")
    lines += cli(
        f"train-attributes --osr {osr} --out {out / 'm.safetensors'} --features gist --ranker linear "
        "--train-per-category 2 --augment-copies 1",
    )
    done = _run(src, ["-c", _FINETUNE, str(osr), str(out / "ft.safetensors")])
    if done.returncode != 0:
        raise SystemExit(f"{src}: fine-tuning failed:\n{done.stderr}")
    spelt = f"; spelt {', '.join(sorted(cli.renamed))}" if cli.renamed else ""
    print(f"{src}: job ran in {time.perf_counter() - t0:.0f} s{spelt}", file=sys.stderr)
    return [line.replace(str(out), "OUT") for line in lines]


def _settle(root: Path) -> None:
    """Give every file under ``root`` the same modification time (``_EPOCH``), so that the inputs
    digest a conversion stores (names, sizes, times) is the same on both sides."""
    for path in root.rglob("*"):
        if path.is_file():
            os.utime(path, ns=(_EPOCH * 10**9, _EPOCH * 10**9))


#: fine-tuning and the settings the CLI does not expose, through the library
_FINETUNE = """
import sys
from pathlib import Path
from relattr_viz.attributes.settings import TrainSettings
from relattr_viz.attributes.train import train_attributes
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


def _mcap_records(path: Path, fresh_inputs: bool) -> list[Any]:
    """Every record of an MCAP; with ``fresh_inputs``, the inputs digest (over file times) masked."""
    import json

    from mcap.reader import make_reader

    with path.open("rb") as fh:
        reader = make_reader(fh)
        out: list[Any] = [("header", reader.get_header().profile)]
        for record in reader.iter_metadata():
            meta = dict(record.metadata)
            for key, value in list(meta.items()):
                if value.startswith("{"):
                    parsed = json.loads(value)
                    if fresh_inputs and isinstance(parsed, dict):
                        digest = parsed if key == "inputs" else parsed.get("inputs")
                        if isinstance(digest, dict) and "sha256" in digest:
                            digest["sha256"] = "FILE TIMES"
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


#: the ``kind`` of localize-many's matrix JSON
_MATRIX_KIND = "relattr-viz localize matrix"


def _results(path: Path, package: Path, hashes: dict[str, str]) -> Any:
    """A results file less what is fresh each run: when it ran and for how long (schema 2 on; the
    matrix's ``seconds``), with ``package`` (where that side imported the package from, so where
    its shipped model lies) read as ``PKG`` and each of ``hashes`` (the SHA-256 of an output the
    job wrote) read as which file it is the hash of."""
    import json

    data = json.loads(path.read_text())
    for key in ("created", "wall_s"):
        data.pop(key, None)
    if data.get("kind") == _MATRIX_KIND:
        data.pop("seconds", None)
    return _relocated(data, str(package), hashes)


def _relocated(value: Any, package: str, hashes: dict[str, str]) -> Any:
    """``value`` with every string that starts with ``package`` (a path into it) made to start
    with ``PKG``, and every string in ``hashes`` replaced by what it names."""
    if isinstance(value, dict):
        return {k: _relocated(v, package, hashes) for k, v in value.items()}
    if isinstance(value, list):
        return [_relocated(v, package, hashes) for v in value]
    if isinstance(value, str):
        if value.startswith(package + os.sep):
            return "PKG" + value[len(package) :]
        return hashes.get(value, value)
    return value


def _hashes(root: Path) -> dict[str, str]:
    """The SHA-256 of each MCAP under ``root`` -> ``sha256 of REL``. The demo's MCAPs hold a
    digest of the sample's fresh file times, so their hashes, which the results files record,
    differ on the two sides while their contents (compared record by record) agree."""
    import hashlib

    return {
        hashlib.sha256(p.read_bytes()).hexdigest(): f"sha256 of {p.relative_to(root)}"
        for p in sorted(root.rglob("*.mcap"))
    }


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
    for name in compacted:
        Path(name).unlink()
    return done


def compare(ref: Path, new: Path, rerun: Path, packages: tuple[Path, Path]) -> list[str]:
    """What differs between the outputs under ``ref`` and under ``new``, written with the package
    imported from ``packages`` (ref's, new's)."""
    problems: list[str] = []
    hashes = _hashes(ref), _hashes(new)
    ref_files = sorted(p.relative_to(ref) for p in ref.rglob("*") if p.is_file())
    new_files = sorted(p.relative_to(new) for p in new.rglob("*") if p.is_file())
    if ref_files != new_files:
        problems.append(f"different files: {set(ref_files) ^ set(new_files)}")
    for rel in ref_files:
        a, b = ref / rel, new / rel
        if not b.exists():
            continue
        if rel.suffix == ".mcap":
            fresh = rel.parent == Path("demo")  # the demo converts the sample it has just written
            if a.stat().st_size != b.stat().st_size or _mcap_records(a, fresh) != _mcap_records(b, fresh):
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
            if _results(a, packages[0], hashes[0]) != _results(b, packages[1], hashes[1]):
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
        problems = compare(base / "ref", base / "new", rerun, (src, ROOT))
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
