"""``bench identify``: fit the paper's 3-DOF structure to manoeuvres of a plant (:mod:`bench.studies.identify`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from bench.studies.identify import identify_command

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--plant", required=True, metavar="NAME", help="a registered plant (e.g. remus-prestero)")
    p.add_argument("--params", default=None, metavar="SET", help="the plant's parameter set (default its default)")
    p.add_argument("--out", type=Path, default=None, metavar="FILE",
                   help="write the identified set as a remus-3dof parameter-set TOML (e.g. plants/remus-3dof.toml)")
    p.add_argument("--name", default=None, metavar="SET",
                   help="the identified set's name (default <plant without 'remus-'>-identified: prestero-identified)")
    p.add_argument("--actuators", default=None, metavar="NAME",
                   help="an actuator preset or 'none' (default the plant's preset when there is one, else none)")
    p.add_argument("--quick", action="store_true", help="every manoeuvre at a fifth of its length (tests)")


def run(args: argparse.Namespace) -> int:
    return identify_command(args.plant, args.params, args.out, args.name, args.actuators, args.quick,
                            getattr(args, "argv", None))
