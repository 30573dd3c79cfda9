"""The `jaxupdate study` command: run a study file on Dask (`study._run.study`) and print its summary."""

from __future__ import annotations

import sys

from ..base._errors import InputError
from ..study._report import summary_lines
from ..study._run import study
from ._common import check_output, positive_int, progress, write_json


def add_parser(sub) -> None:
    """The `study` subcommand."""
    p = sub.add_parser("study", help="run a study: many realizations of update, one task each on Dask")
    p.add_argument("spec", help="study file (jaxupdate.study/1, .toml or .json)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (run again with it to resume)")
    how = p.add_mutually_exclusive_group()
    how.add_argument("--serial", action="store_true", help="run in this process, one realization after the other")
    how.add_argument("--scheduler", metavar="ADDRESS", help="address of a running Dask scheduler (tcp://host:8786)")
    p.add_argument("--workers", type=positive_int, default=None, help="local cluster size (default: one per core)")
    p.add_argument("--json", metavar="FILE", help="write the summary here too")
    p.set_defaults(func=cmd_study)


def cmd_study(args) -> int:
    if args.workers and (args.serial or args.scheduler):
        raise InputError("--workers sizes the local cluster; leave it out with --serial or --scheduler",
                         source="argument", field="--workers")
    check_output(args.json, [args.spec])
    from ..study._file import read_study
    from ..study._store import StudyStore

    st = read_study(args.spec)
    StudyStore(args.out, st, [args.spec]).check()
    res = study(st, args.out, serial=args.serial, scheduler=args.scheduler, workers=args.workers, progress=progress)
    for line in summary_lines(res.summary):
        print(line)
    print(f"{len(res.ran)} run now, {len(res.resumed)} resumed; {res.engine}; wall {res.wall_s:.1f} s")
    for key in ("json", "csv", "report"):
        print(f"{key}: {res.paths[key]}")
    if args.json:
        write_json(args.json, res.summary, [args.spec])
    if res.lost:
        print(f"jaxupdate: error: {len(res.lost)} realizations lost their workers repeatedly ({', '.join(res.lost[:5])}); "
              "run the same command again to retry them", file=sys.stderr)
        return 1
    return 0
