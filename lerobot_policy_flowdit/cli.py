"""`action-agent`: the project's own commands (what LeRobot's lerobot-train / lerobot-eval do not cover)."""

from __future__ import annotations

import argparse
import sys

STAGE1_COMMANDS = ("imagine", "suite", "merge", "experiment")


def _params(args: argparse.Namespace) -> int:
    from lerobot_flowdit.configuration_flowdit import FlowDiTConfig
    from lerobot_flowdit.params import format_table, parameter_table

    config = FlowDiTConfig(model_preset=args.preset, device="cpu")
    print(f"FlowDiT preset {args.preset!r} with DINOv2-base (768) and CLIP ViT-B/32 text (512) frozen; "
          "frozen encoders are not counted.")
    print(format_table(parameter_table(config)))
    return 0


def _demo(args: argparse.Namespace) -> int:
    from lerobot_policy_flowdit.demo import run_demo

    return run_demo(out=args.out, quick=args.quick, gap_fraction=args.gap_fraction)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "run":
        from lerobot_policy_flowdit.run import main as run_main

        return run_main(argv[1:])
    if argv and argv[0] == "report":
        from lerobot_policy_flowdit.report import main as report_main

        return report_main(argv[1:])
    if argv and argv[0] in STAGE1_COMMANDS:
        from stage1_agent.cli import main as stage1_main

        return stage1_main(argv)

    parser = argparse.ArgumentParser(prog="action-agent", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    params = sub.add_parser("params", help="print FlowDiT's trainable parameters per part")
    params.add_argument("--preset", default="paper", choices=["paper", "small", "tiny"])
    params.set_defaults(func=_params)
    demo = sub.add_parser("demo", help="the whole pipeline offline on a CPU, then a results table")
    demo.add_argument("--out", default="outputs/demo")
    demo.add_argument("--quick", action="store_true", help="smallest sizes (a smoke run, not a measurement)")
    demo.add_argument("--gap-fraction", type=float, default=None,
                      help="share of training episodes whose reference differs from the world (look, start, camera)")
    demo.set_defaults(func=_demo)
    sub.add_parser("run", help="instruction + photo or sim task -> Stage I video -> FlowDiT commands")
    sub.add_parser("report", help="the paper's results tables for a checkpoint, from lerobot-eval runs")
    for name in STAGE1_COMMANDS:
        sub.add_parser(name, help=f"Stage I: {name} (see `action-agent {name} --help`)")
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
