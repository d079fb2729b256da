"""Record the demo's shown trial with the whole-database tabs in front (for a screenshot).

    python scripts/wholedb_tab_recording.py demo-out recordings/demo-wholedb.rrd
    ../shared/tools/rrd-screenshot recordings/demo-wholedb.rrd docs/demo-wholedb.jpg

Localizes the demo's two MCAPs again with the demo's settings but ``--trials`` trials (default
10; the whole-database protocol does not depend on the trials) and records them as
``relattr-viz demo`` does, except that the map panel opens on "Whole database: top matches" and
the plot panel on "Whole database: R@K". Nothing else differs.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import rerun.blueprint as rrb

import relattr_viz.viz.blueprint as blueprint
from relattr_viz.localization import ProtocolConfig
from relattr_viz.sample.generate import SAMPLE_DATES
from relattr_viz.stages.localize import LocalizeRequest, run_localize
from relattr_viz.stages.record import RecordOptions


def _last_tab_first(make):  # type: ignore[no-untyped-def]
    def wrapped(*args: object, **kwargs: object) -> rrb.Tabs:
        tabs = make(*args, **kwargs)
        extra: Sequence[object] = args[-1] if args and isinstance(args[-1], tuple | list) else ()
        if not extra:
            return tabs  # type: ignore[no-any-return]
        return rrb.Tabs(*tabs.contents, active_tab=len(tabs.contents) - len(extra))

    return wrapped


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("demo_out", type=Path, help="the demo's output folder (holds the two MCAPs)")
    ap.add_argument("rrd", type=Path, help="recording to write")
    ap.add_argument("--trials", type=int, default=10)
    args = ap.parse_args()
    blueprint._map_views = _last_tab_first(blueprint._map_views)  # type: ignore[assignment]
    blueprint._plots = _last_tab_first(blueprint._plots)  # type: ignore[assignment]
    db, q = (args.demo_out / f"{date}.mcap" for date in SAMPLE_DATES)
    config = ProtocolConfig(trials=args.trials)
    run_localize(LocalizeRequest(db, q, config, recording=RecordOptions(args.rrd, force=True)))
    print(f"wrote {args.rrd}")


if __name__ == "__main__":
    main()
