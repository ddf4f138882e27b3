"""The ``--scheduler`` / ``--workers`` options of the commands that run studies."""

from __future__ import annotations

import argparse


def add_cluster_arguments(p: argparse.ArgumentParser) -> None:
    """Where the study's runs go (default: a process pool on the local cores)."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on a running Dask scheduler, e.g. tcp://host:8786 (needs `distributed`)",
    )
    g.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="run on a Dask LocalCluster of N worker processes, started and closed by "
        "the command (needs `distributed`)",
    )
