"""`magbench gui [--sim [--reference] [--variation NAME]] [--bench BENCH.toml] [--db PATH|URL]`:
the technician's window."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from app.commands._store_args import DB_HELP
from procedures.store.select import db_arg, resolve_db

if TYPE_CHECKING:
    from procedures.simbench import SimOptions


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the `gui` subcommand."""
    p = subparsers.add_parser(
        "gui",
        help="open the technician GUI",
        description="Open the technician's window: connect the bench, run a procedure, "
        "watch it live, review results and sessions, issue certificates.",
    )
    p.add_argument("--sim", action="store_true",
                   help="practice mode: start the simulators in-process and connect to them")
    p.add_argument("--bench", type=Path, default=None, metavar="BENCH.toml",
                   help="bench file (default: the built-in simulated bench)")
    p.add_argument("--db", type=db_arg, default=None, metavar="PATH|URL", help=DB_HELP)
    p.add_argument("--lab", type=Path, default=None, metavar="FILE",
                   help="lab file for certificates (default: lab.toml next to the store)")
    p.add_argument("--reference", action="store_true",
                   help="with --sim on the built-in bench: a simulated reference magnetometer "
                   "too (as magbench run --sim --reference)")
    p.add_argument("--variation", metavar="NAME", default="none",
                   help="with --sim: how the simulated field varies (as magbench run --sim)")
    p.set_defaults(func=run)


def _sim_options(args: argparse.Namespace) -> SimOptions | None:
    """The practice options `--reference` / `--variation` ask for (None: the defaults);
    a misused flag is one line, exit 2, before any window opens."""
    from app.commands.run import check_sim_field
    from app.errors import UserError

    if not args.reference and args.variation == "none":
        return None
    flag = "--reference" if args.reference else "--variation"
    if not args.sim:
        raise UserError(f"{flag}: only with --sim (practice mode)")
    check_sim_field(args)
    from procedures.simbench import DEFAULT_SOAK_TIME_SCALE, SimOptions

    return SimOptions(soak_time_scale=DEFAULT_SOAK_TIME_SCALE, variation=args.variation,
                      reference=args.reference)


def run(args: argparse.Namespace) -> int:
    """Build the services (bench file and store are checked first: a bad URL, a server
    that does not answer or refused credentials is one line, exit 2, no window), then run
    the window."""
    from app.gui.services import GuiServices

    services = GuiServices(db_path=resolve_db(args.db), bench_path=args.bench,
                           lab_path=args.lab, sim_options=_sim_options(args))
    services.bench()  # a bad bench file is a one-line error before any window opens
    from PySide6.QtWidgets import QApplication

    from app.gui.main_window import MainWindow, tune_process
    from app.gui.quit_signals import closing_on_signals

    app = QApplication.instance() or QApplication(["magbench"])
    window = MainWindow(services, sim=args.sim)
    window.show()
    tune_process()
    if args.sim:
        window.connect_devices()
    # SIGTERM or Ctrl+C: the window closes as on "Yes, abort" (table stopped, data kept)
    with closing_on_signals(window, window.close_without_asking):
        return int(app.exec())
