"""The `asv-envs` command line: reproduce the paper, run a demo, benchmark speed."""

from __future__ import annotations

import argparse
import sys


def _limits(text):
    if text is None or text.lower() == "none":
        return None
    try:
        vals = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--actuator-limits must be three numbers like 2,2,1.5, got {text!r}") from None
    if len(vals) != 3 or min(vals) <= 0:
        raise argparse.ArgumentTypeError(f"--actuator-limits must be three positive numbers like 2,2,1.5, got {text!r}")
    return vals


def _cmd_reproduce(args):
    from .reproduce import reproduce

    scenario = {"peng2020": "peng2020"}.get(args.paper)
    if scenario is None:
        print(f"unknown paper {args.paper!r}; known: peng2020", file=sys.stderr)
        return 2
    m = reproduce(args.out, scenario=scenario, actuator_limits=args.actuator_limits, duration=args.duration,
                  progress=not args.quiet)
    _print_summary(m)
    print(f"wrote {args.out}/trajectory.npz, metrics.json and {len(m.get('figures', []))} figures")
    return 0 if all(m["claims"].values()) else 1


def _print_summary(m):
    lim = m["actuator_limits"]
    print(f"scenario {m['scenario']}, {m['duration_s']:.1f} s, actuator limits {lim if lim else 'none'}, "
          f"simulation wall time {m['wall_time_s']:.2f} s")
    print(f"  closest pair          {m['closest_pair_m']:.3f} m   (R = {m['collision_radius_R_m']})")
    print(f"  longest edge          {m['longest_edge_m']:.3f} m   (R_bar_m = {m['connectivity_bound_R_bar_m_m']})")
    if m["closest_obstacle_clearance_m"] is not None:
        print(f"  closest obstacle      {m['closest_obstacle_clearance_m']:.3f} m clearance to the disc")
    for name, ph in m["formation_error_by_phase"].items():
        print(f"  formation error {name:<13s} {ph['from_s']:5.0f}-{ph['to_s']:5.0f} s: max {ph['max_m']:.4f} m, rms {ph['rms_m']:.4f} m")
    print(f"  observer velocity error RMS after 5 s: {m['observer_velocity_error_rms_after_5s_total']:.2e} m/s")
    print(f"  peak |tau|: {', '.join(f'{x:.2f}' for x in m['peak_forces'])} (N, N, N m)")
    for claim, ok in m["claims"].items():
        print(f"  [{'PASS' if ok else 'FAIL'}] {claim}")
    for claim, ok in m.get("informational", {}).items():
        print(f"  [{'yes' if ok else 'no '}] {claim} (informational: the paper claims it without actuator limits)")


def _cmd_bench(args):
    from .bench import main as bench_main

    return bench_main(args)


def main(argv=None):
    p = argparse.ArgumentParser(prog="asv-envs", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("reproduce", help="reproduce a paper's simulation (trajectory.npz, metrics.json, figures)")
    r.add_argument("paper", help="which paper: peng2020")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument("--actuator-limits", type=_limits, default=None, metavar="U,V,R",
                   help="clip tau to these limits [N,N,N m], e.g. 2,2,1.5 (default: none, as in the paper)")
    r.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scenario's 250 s)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=_cmd_reproduce)
    b = sub.add_parser("bench", help="throughput benchmark (optionally against VMAS and MPE2)")
    b.add_argument("--json", action="store_true", help="print JSON instead of a table")
    b.add_argument("--peers", action="store_true", help="also measure VMAS navigation and MPE2 simple_spread")
    b.add_argument("--quick", action="store_true", help="shorter measurements")
    b.set_defaults(func=_cmd_bench)
    args = p.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
