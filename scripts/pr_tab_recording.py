"""Record the demo's shown trial with the PR-curve tab in front (for the README's screenshot).

    python scripts/pr_tab_recording.py demo-out recordings/demo-pr.rrd
    ../shared/tools/rrd-screenshot recordings/demo-pr.rrd docs/demo-pr.jpg 1600x1000 .venv/bin/rerun

Localizes the demo's two MCAPs again with the demo's settings (the same trials: the protocol is
deterministic for its seed) and records them as ``relattr-viz demo`` does, except that the plot
panel opens on its "PR curve" tab instead of "AP per query". Nothing else differs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import rerun.blueprint as rrb

import relattr_viz.viz.blueprint as blueprint
from relattr_viz.sample.generate import SAMPLE_DATES
from relattr_viz.stages.localize import LocalizeRequest, run_localize
from relattr_viz.stages.record import RecordOptions


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("demo_out", type=Path, help="the demo's output folder (holds the two MCAPs)")
    ap.add_argument("rrd", type=Path, help="recording to write")
    args = ap.parse_args()
    plots = blueprint._plots

    def pr_first(methods: object, pr_curve: bool) -> rrb.Tabs:
        tabs = plots(methods, pr_curve)  # type: ignore[arg-type]
        names = [getattr(v, "name", None) for v in tabs.contents]
        return rrb.Tabs(*tabs.contents, active_tab=names.index("PR curve"))

    blueprint._plots = pr_first  # type: ignore[assignment]
    db, q = (args.demo_out / f"{date}.mcap" for date in SAMPLE_DATES)
    run_localize(LocalizeRequest(db, q, recording=RecordOptions(args.rrd, force=True)))
    print(f"wrote {args.rrd}")


if __name__ == "__main__":
    main()
