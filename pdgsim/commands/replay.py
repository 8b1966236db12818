"""``pdgsim replay RUN.mcap --plant P --out OUT.mcap [--commanded]``: logged controls, open loop.

Re-applies the logged ``/pdg/control`` sequence of a run on plant P from the logged initial
state, with the run's disturbance and wind realisation (:func:`pdgsim.studies.replay.replay_run`),
and logs the replay to OUT.mcap (a run log like any other: ``pdgsim report``, ``pdgsim compare``).
``--commanded`` replays the commanded ``u_cmd`` instead of the applied ``u``. Exit 0 when the
replay was flown, 2 on bad input.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pdgsim.errors import BadInput
from pdgsim.simulation.plants import PLANTS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_log", metavar="RUN.mcap", help="run log to replay")
    parser.add_argument("--plant", required=True, metavar="P", help=f"one of: {', '.join(PLANTS)}")
    parser.add_argument("--out", required=True, metavar="OUT.mcap", help="replay log to write")
    parser.add_argument("--commanded", action="store_true",
                        help="replay the commanded controls (u_cmd) instead of the applied ones")


def run(args: argparse.Namespace) -> int:
    from pdgsim.studies.replay import replay_run

    if args.plant not in PLANTS:
        raise BadInput(f"--plant: unknown plant {args.plant!r} (expected one of: "
                       f"{', '.join(PLANTS)})")
    out = Path(args.out)
    if not out.parent.is_dir():
        raise BadInput(f"--out: {out}: directory {out.parent} does not exist")
    if out.resolve() == Path(args.run_log).resolve():
        raise BadInput(f"--out: {out}: would overwrite the log being replayed")
    try:
        result = replay_run(args.run_log, args.plant, out, commanded=args.commanded)
    except OSError as exc:
        raise BadInput(f"--out: {out}: cannot write ({exc.strerror or exc})") from None
    print(f"replay of {args.run_log} on {args.plant}: ended at t = {result.t_end:.2f} s "
          f"({result.reason}), {result.samples} samples; log: {out}")
    return 0
