"""``neusoga bench``: backend comparison, end-to-end profile, Open3D Poisson peer.

Registered by `neusoga_warp.cli.build_parser`.
"""

from __future__ import annotations

import argparse


def cmd_bench(args) -> int:
    from ..benchmark import main_from_args

    return main_from_args(args)


def register(subparsers) -> None:
    from ..benchmark import add_arguments

    p = subparsers.add_parser(
        "bench",
        help="benchmark backends, the end-to-end pipeline and Open3D Poisson",
        description="Backend comparison (every backend/device present x grid sizes), the "
        "end-to-end stage profile with peak memory, and Open3D Poisson (with its "
        "normal estimation) on the same cloud. Writes a table and JSON.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    add_arguments(p)
    p.set_defaults(func=cmd_bench)
