"""``dlsm validate --out DIR [--quick]``: the paper's validation section, DLSM against exact and VWS."""

from __future__ import annotations

import sys
from pathlib import Path


def add_parser(sub):
    p = sub.add_parser("validate", help="run the validation suite and write its report")
    p.add_argument("--out", default="results/validation", help="output folder")
    p.add_argument("--quick", action="store_true", help="coarser lr, fewer points (a few minutes)")
    p.add_argument("--only", nargs="*", default=None, help="run only these studies")
    p.add_argument("--strict", action="store_true", help="exit 1 if an acceptance figure fails")
    return p


def run(args) -> int:
    from dlsm_plugin.validation.report import criteria, write_report
    from dlsm_plugin.validation.suite import STUDIES, SuiteConfig, run_suite
    from dlsm_plugin.errors import SceneError

    for name in args.only or ():
        if name not in STUDIES:
            raise SceneError("--only", name, f"known studies: {', '.join(STUDIES)}")
    cfg = SuiteConfig.quick_config() if args.quick else SuiteConfig()
    results = run_suite(
        cfg, only=tuple(args.only) if args.only else None, progress=lambda msg: print(msg, file=sys.stderr, flush=True)
    )
    report = write_report(results, Path(args.out))
    crit = criteria(results)
    for c, ok, m in crit:
        print(f"{'PASS' if ok else 'FAIL'}  {c}: {m}")
    print(f"report: {report}")
    return 1 if args.strict and not all(ok for _, ok, _ in crit) else 0


__all__ = ["add_parser", "run"]
