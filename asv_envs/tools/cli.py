"""The `asv-envs` command line: reproduce the paper, benchmark speed."""

from __future__ import annotations

import argparse
import math
import sys

EXIT_OK = 0  # every claim passed (bench: finished)
EXIT_CLAIM_FAILED = 1  # the run finished and its files were written, but a claim of the paper failed
EXIT_USAGE = 2  # bad arguments or an unusable --out, found before anything ran or was written (argparse's code)
EXIT_ERROR = 3  # crash or I/O error while running or writing; an existing --out is left as it was

EXIT_CODES = f"""exit codes:
  {EXIT_OK}  ok: every claim passed
  {EXIT_CLAIM_FAILED}  a claim failed (the run finished; its files were written)
  {EXIT_USAGE}  usage error: bad argument or unusable --out (nothing ran, nothing written)
  {EXIT_ERROR}  crash or I/O error (one-line message; --debug for the traceback); --out left as it was
"""


def _limits(text):
    if text is None or text.lower() == "none":
        return None
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be three numbers like 2,2,1.5, got {text!r}") from None
    if len(vals) != 3 or not all(math.isfinite(v) and v > 0 for v in vals):
        raise argparse.ArgumentTypeError(f"must be three finite positive numbers like 2,2,1.5, got {text!r}")
    return vals


def _duration(text):
    try:
        d = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of seconds, got {text!r}") from None
    if not (math.isfinite(d) and d > 0):
        raise argparse.ArgumentTypeError(f"must be a finite positive number of seconds, got {text!r}")
    return d


def _cmd_reproduce(args):
    from .reproduce import check_arguments, check_output_dir, reproduce

    scenario = {"peng2020": "peng2020"}[args.paper]
    try:  # every argument, before anything runs or touches the disk
        check_arguments(scenario, actuator_limits=args.actuator_limits, duration=args.duration)
        check_output_dir(args.out, overwrite=args.overwrite)
    except (ValueError, TypeError) as e:
        args.parser.error(str(e))  # exits with EXIT_USAGE
    m = reproduce(args.out, scenario=scenario, actuator_limits=args.actuator_limits, duration=args.duration,
                  progress=not args.quiet, figures=args.figures, overwrite=args.overwrite)
    _print_summary(m)
    n_fig = len(m.get("figures", []))
    print(f"wrote {args.out}/trajectory.npz, metrics.json" +
          (f" and {n_fig} figures" if n_fig else " (add --figures for Figs 3-8)"))
    return EXIT_OK if all(m["claims"].values()) else EXIT_CLAIM_FAILED


def _print_summary(m):
    lim = m["actuator_limits"]
    print(f"scenario {m['scenario']}, {m['duration_s']:.2f} s, actuator limits {lim if lim else 'none'}, "
          f"simulation wall time {m['wall_time_s']:.2f} s")
    print(f"  closest pair          {m['closest_pair_m']:.3f} m   (R = {m['collision_radius_R_m']})")
    print(f"  longest edge          {m['longest_edge_m']:.3f} m   (R_bar_m = {m['connectivity_bound_R_bar_m_m']})")
    if m["closest_obstacle_clearance_m"] is not None:
        print(f"  closest obstacle      {m['closest_obstacle_clearance_m']:.3f} m clearance to the disc")
    for name, ph in m["formation_error_by_phase"].items():
        print(f"  formation error {name:<13s} {ph['from_s']:5.0f}-{ph['to_s']:5.4g} s: max {ph['max_m']:.4f} m, rms {ph['rms_m']:.4f} m")
    if m["observer_velocity_error_rms_after_5s_total"] is not None:
        print(f"  observer velocity error RMS after 5 s: {m['observer_velocity_error_rms_after_5s_total']:.2e} m/s")
    print(f"  peak |tau|: {', '.join(f'{x:.2f}' for x in m['peak_forces'])} (N, N, N m)")
    for claim, ok in m["claims"].items():
        print(f"  [{'PASS' if ok else 'FAIL'}] {claim}")
    for claim, ok in m.get("informational", {}).items():
        print(f"  [{'yes' if ok else 'no '}] {claim} (informational: the paper claims it without actuator limits)")


def _cmd_bench(args):
    from .bench import main as bench_main

    return bench_main(args)


def _parser():
    fmt = argparse.RawDescriptionHelpFormatter
    p = argparse.ArgumentParser(prog="asv-envs", description=__doc__, formatter_class=fmt,
                                epilog="reproduce " + EXIT_CODES + "(bench: 0 every speed target met, 1 one missed)")
    sub = p.add_subparsers(dest="cmd", required=True)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--debug", action="store_true", help="on a crash, print the traceback too")
    r = sub.add_parser("reproduce", parents=[common], formatter_class=fmt, epilog=EXIT_CODES,
                       help="reproduce a paper's simulation (trajectory.npz, metrics.json, optional figures)",
                       description="Run the paper's simulation and check its claims. Writes trajectory.npz and\n"
                                   "metrics.json (and with --figures the paper's Figs 3-8 as PNG) into a temporary\n"
                                   "directory beside --out that is then renamed to --out.")
    r.add_argument("paper", choices=["peng2020"], help="which paper: peng2020")
    r.add_argument("--out", required=True, help="output directory; must be absent or empty (or see --overwrite)")
    r.add_argument("--overwrite", action="store_true", help="replace an earlier result in --out (a directory holding only trajectory.npz, metrics.json, "
                        "fig*.png; those are removed)")
    r.add_argument("--figures", action="store_true", help="also draw the paper's Figs 3-8 as PNG (about 1-2 s more)")
    r.add_argument("--actuator-limits", type=_limits, default=None, metavar="U,V,R",
                   help="clip tau to these finite positive limits [N,N,N m], e.g. 2,2,1.5 "
                        "(default: none, as in the paper)")
    r.add_argument("--duration", type=_duration, default=None, metavar="SECONDS",
                   help="simulated seconds, from 0.05 (one 0.05 s sample) to 10x the scenario's (peng2020: "
                        "2500); rounded to the 0.05 s sample grid (default: the scenario's 250 s)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=_cmd_reproduce, parser=r)
    b = sub.add_parser("bench", parents=[common], help="throughput benchmark (optionally against VMAS and MPE2)")
    b.add_argument("--json", action="store_true", help="print JSON instead of a table")
    b.add_argument("--peers", action="store_true", help="also measure VMAS navigation and MPE2 simple_spread")
    b.add_argument("--quick", action="store_true", help="shorter measurements")
    b.add_argument("--compare", metavar="REV", default=None,
                   help="also run commit REV's own `bench --json` (same run, a copy of its tree) and print both side by side")
    b.set_defaults(func=_cmd_bench, parser=b)
    return p


def main(argv=None):
    args = _parser().parse_args(argv)  # a usage error exits here with EXIT_USAGE
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("asv-envs: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 -- the command's contract: one line and EXIT_ERROR, no traceback
        if args.debug:
            import traceback

            traceback.print_exc()
        msg = " ".join(str(e).split()) or "(no message)"
        print(f"asv-envs: error: {type(e).__name__}: {msg}" + ("" if args.debug else " (--debug for the traceback)"),
              file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
