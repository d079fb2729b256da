"""Equal-bytes baselines on two converted sessions: the class-protocol table with every code, what
each code costs to fit, and what a query costs to scan, against the full-feature nearest neighbour.

Run: ``.venv/bin/python benchmarks/bench_codes.py DB.mcap Q.mcap [--trials 100 --seed 0]``.

The ``*-osr`` codes come from ``--fits-from`` (default: the shipped default model). MCAPs made by
an earlier file of the same model (the same rankers, before its code fits were added) are accepted
with ``--descriptor-model OLD``: every tensor but ``codes.*`` must be identical, so the
descriptors are exactly those the fits' model makes.

Fit cost: per ``-map`` method, the first call of the run's code book (PCA shared with the other
map codes of the run, fit, encoding every database image and preparing every query), one thread.
Scan cost: every query against the whole database, per query, each method's own distance kernel
(Hamming table scan, PQ ADC table scan, float L2), with the ratio to ``nn-feature`` in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import torch

from relattr_viz.attributes.model import default_model_path, load_model
from relattr_viz.attributes.model_file import read_model_file
from relattr_viz.localization import ProtocolConfig, run_protocol
from relattr_viz.localization.codebook import CodeBook
from relattr_viz.localization.methods import METHOD_GROUPS, METHODS, Kind
from relattr_viz.localization.trial import FeatureCache
from relattr_viz.runs.sessions import load_session


def _same_rankers(fits_model: Path, descriptor_model: Path) -> None:
    a, b = read_model_file(fits_model), read_model_file(descriptor_model)
    names = {n for n in a.tensors if not n.startswith("codes.")}
    if names != set(b.tensors) - {n for n in b.tensors if n.startswith("codes.")}:
        raise SystemExit(f"{descriptor_model} and {fits_model} hold different tensors")
    for n in names:
        if a.tensors[n].dtype != b.tensors[n].dtype or not torch.equal(a.tensors[n], b.tensors[n]):
            raise SystemExit(f"{descriptor_model} and {fits_model} differ in tensor {n}")


def _per_query_ms(fn: Any, n_q: int, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return 1000.0 * best / max(n_q, 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("database", type=Path)
    ap.add_argument("queries", type=Path)
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--methods", default="all", help="methods or groups (paper, codes, all)")
    ap.add_argument("--fits-from", type=Path, default=None, help="model file with the OSR code fits")
    ap.add_argument("--descriptor-model", type=Path, default=None, help="the model that made the MCAPs")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    fits_path = args.fits_from or default_model_path()
    model = load_model(fits_path, device="cpu")
    db, q = load_session(args.database), load_session(args.queries)
    if db.channel.model_sha256 != model.sha256:
        if (
            args.descriptor_model is None
            or load_model(args.descriptor_model).sha256 != db.channel.model_sha256
        ):
            raise SystemExit("the MCAPs were made by another model: pass it with --descriptor-model")
        _same_rankers(fits_path, args.descriptor_model)
    names = [n.strip() for n in args.methods.split(",") if n.strip()]
    methods = tuple(dict.fromkeys(m for n in names for m in METHOD_GROUPS.get(n, (n,))))
    config = ProtocolConfig(trials=args.trials, seed=args.seed, methods=methods)
    print(
        f"{db.session} (database, {len(db.descriptors)}) vs {q.session} (queries, {len(q.descriptors)}); "
        f"{args.trials} trials, seed {args.seed}; cores {os.cpu_count()}, load "
        f"{tuple(round(v, 1) for v in os.getloadavg())}"
    )
    t0 = time.perf_counter()
    res = run_protocol(db.descriptors, q.descriptors, config, code_fits=model.code_fits, workers=1)
    wall = time.perf_counter() - t0
    print(f"protocol: {wall:.1f} s for {len(methods)} methods\n")
    print(f"{'method':24s} {'bytes':>6s}  {'mAP +- std':>15s} {'chance':>6s} {'R@1':>6s}  fit")
    for m, s in res.summary.items():
        c = res.codes.get(m, {})
        fit = f"{c['fit']}, {c['bits']} bits, {c.get('centroids', '')}" if c else ""
        print(
            f"{m:24s} {int(s['bytes_per_descriptor']):>6d}  {s['map_mean']:.3f} +- {s['map_std']:.3f} "
            f"{s['chance_mean']:.3f} {s['recall_at_1']:.3f}  {fit.rstrip(', ')}"
        )
    costs = _costs(db.descriptors, q.descriptors, config, model.code_fits)
    print("\nfit (map codes) and scan of every query against the whole database, one thread:")
    base = costs["nn-feature"]["scan_ms_per_query"]
    for m, c in costs.items():
        fit = f"fit {c['fit_s']:6.2f} s" if "fit_s" in c else " " * 12
        ratio = c["scan_ms_per_query"] / base if base else float("nan")
        print(f"  {m:24s} {fit}  scan {c['scan_ms_per_query']:8.4f} ms/query ({ratio:5.3f} x nn-feature)")
    if args.json is not None:
        doc = {"wall_s": wall, "results": res.to_dict(), "costs": costs}
        args.json.write_text(json.dumps(doc, indent=1, default=float) + "\n")
        print(f"wrote {args.json}")


def _costs(database: Any, queries: Any, config: ProtocolConfig, fits: Any) -> dict[str, dict[str, float]]:
    book = CodeBook(database, queries, config.prototypes, config.seed, fits, config.methods)
    n_q = len(queries)
    out: dict[str, dict[str, float]] = {}
    feats = FeatureCache.build(database, queries, ("nn-feature",))
    assert feats is not None

    def l2() -> None:
        for s in range(0, n_q, config.query_block):
            qb = feats.q[s : s + config.query_block]
            d2 = qb @ feats.db.T
            d2 *= -2.0
            d2 += feats.q_sqnorm[s : s + config.query_block, None]
            d2 += feats.db_sqnorm[None, :]

    out["nn-feature"] = {"scan_ms_per_query": _per_query_ms(l2, n_q)}
    for m in config.methods:
        spec = METHODS[m]
        if spec.kind is not Kind.CODE:
            continue
        t0 = time.perf_counter()
        enc = book.encoded(spec)
        entry = (
            {"fit_s": time.perf_counter() - t0} if spec.code is not None and spec.code.fit == "map" else {}
        )
        view = enc.database_view()

        def scan(enc: Any = enc, view: Any = view) -> None:
            for s in range(0, n_q, config.query_block):
                enc.distances(slice(s, s + config.query_block), view)

        entry["scan_ms_per_query"] = _per_query_ms(scan, n_q)
        out[m] = entry
    return out


if __name__ == "__main__":
    main()
