"""The options that every command running the protocol shares, with their defaults from
:class:`~relattr_viz.localization.ProtocolConfig`: one alias each, and :class:`ProtocolFlags`, the
block of the six that localize and localize-many take alike."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from relattr_viz.cli.defaults import default
from relattr_viz.localization.config import ProtocolConfig, WholeDatabaseConfig
from relattr_viz.localization.methods import CODE_METHODS, DEFAULT_METHODS, METHOD_GROUPS, PAPER_METHODS

__all__ = [
    "Classes",
    "Draws",
    "FitSession",
    "Methods",
    "PositiveRadius",
    "ProtocolFlags",
    "Prototypes",
    "Seed",
    "Trials",
    "WholeDatabase",
    "chosen_methods",
    "classes_default",
    "draws_default",
    "prototypes_default",
    "radius_default",
    "seed_default",
    "top_k_default",
    "trials_default",
]

METHODS_HELP = (
    "Comma-separated methods or groups. Default: the yardstick, "
    + ", ".join(DEFAULT_METHODS)
    + " (each paper method beside the PQ code of its bytes fit on OSR, disjoint from the database, "
    "and fit on the database itself, the transductive reference). paper: the paper's methods and "
    "the references, "
    + ", ".join(PAPER_METHODS)
    + ". The equal-bytes codes of the feature (codes; codes-map, codes-osr), <scheme>-<size>-<fit>: "
    + ", ".join(CODE_METHODS)
    + ". codes-session: <pca-sign|itq|pq>-<brs|rrs>-session, fit on the session named by the "
    "fit-session option (localize, frontier). "
    "all: every method but the -session ones."
)

Trials = Annotated[int, typer.Option(help="Trials of sampled place classes.")]
Classes = Annotated[int, typer.Option(help="Place classes sampled per trial.")]
Prototypes = Annotated[int, typer.Option(help="Prototype images N per trial.")]
Seed = Annotated[int, typer.Option(help="Seed of every random choice.")]
Methods = Annotated[str, typer.Option(help=METHODS_HELP)]
PositiveRadius = Annotated[
    float,
    typer.Option(help="Metric-space protocol: a database frame within this many metres is a correct match."),
]
WholeDatabase = Annotated[
    bool,
    typer.Option(
        "--whole-database/--no-whole-database",
        help="Also run the VPR protocol: every query ranks the whole database (positives within "
        "--positive-radius), printed as its own table.",
    ),
]
FitSession = Annotated[
    Path | None,
    typer.Option(
        help="Fit the -session codes (pq-brs-session, pq-rrs-session, codes-session) on this other "
        "converted session's features: data disjoint from the database and the queries.",
    ),
]
Draws = Annotated[
    int, typer.Option(help="Whole-database protocol: seeded draws of N prototypes from the whole database.")
]

trials_default: int = default(ProtocolConfig, "trials")
classes_default: int = default(ProtocolConfig, "classes")
prototypes_default: int = default(ProtocolConfig, "prototypes")
seed_default: int = default(ProtocolConfig, "seed")
top_k_default: int = default(ProtocolConfig, "top_k")
radius_default: float = default(ProtocolConfig, "positive_radius")
draws_default: int = default(WholeDatabaseConfig, "draws")


def chosen_methods(text: str) -> tuple[str, ...] | None:
    """The methods named in ``--methods`` (comma-separated, groups expanded in place, each
    method once); None when the option is not given (the default). Commas that name nothing
    (``,``, ``brs,,rrs``) are a usage error, not the default."""
    if not text.strip():
        return None
    parts = [m.strip() for m in text.split(",")]
    if not all(parts):
        raise typer.BadParameter(
            f"{text!r} holds an empty name; give comma-separated methods, e.g. brs,rrs",
            param_hint="'--methods'",
        )
    chosen: list[str] = []
    for name in parts:
        chosen.extend(METHOD_GROUPS.get(name, (name,)))
    return tuple(dict.fromkeys(chosen))


@dataclass(frozen=True)
class ProtocolFlags:
    """The protocol's trials, classes, prototypes, seed, methods and positive radius."""

    trials: Trials = trials_default
    classes: Classes = classes_default
    prototypes: Prototypes = prototypes_default
    seed: Seed = seed_default
    methods: Methods = ""
    positive_radius: PositiveRadius = radius_default

    def chosen(self) -> tuple[str, ...] | None:
        """The methods named in ``--methods`` (:func:`chosen_methods`), None when not given."""
        return chosen_methods(self.methods)

    def config(self, top_k: int = top_k_default) -> ProtocolConfig:
        """The protocol configuration (the default methods where ``--methods`` is not given)."""
        return ProtocolConfig(
            trials=self.trials,
            classes=self.classes,
            prototypes=self.prototypes,
            seed=self.seed,
            methods=self.chosen() or DEFAULT_METHODS,
            top_k=top_k,
            positive_radius=self.positive_radius,
        )
