"""Command line: ``python -m popsan_lite {train,evaluate,quickstart,bench} ...``.

Every field of ``TrainConfig`` is a ``train`` option (``--actor-lr``, ``--in-pop``, ...); the
ones left unset take the paper's default for the chosen algorithm, actor and task. Mistakes
(an unknown task, a discrete action space, an invalid option) end with one sentence on stderr
and exit status 2, never a traceback.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import typing

from .config import ACTORS, ALGOS, TrainConfig, UsageError, make_config

POSITIONAL = {"algo", "actor", "env", "steps", "seed"}


def add_config_options(parser: argparse.ArgumentParser) -> None:
    hints = typing.get_type_hints(TrainConfig)
    for f in dataclasses.fields(TrainConfig):
        if not f.metadata.get("cli", True) or f.name in ("algo", "actor"):
            continue
        flag = "--" + f.name.replace("_", "-")
        hint = hints[f.name]
        base = [a for a in typing.get_args(hint) if a is not type(None)] or [hint]
        kind = base[0]
        default_text = "algorithm/actor/task default" if f.default is None else f.default
        if kind is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=None,
                                help=f"(default: {default_text})")
        elif f.name == "hidden":
            parser.add_argument(flag, type=int, nargs="+", default=None, help="hidden layer sizes (default: 256 256)")
        else:
            parser.add_argument(flag, type=kind, default=None, help=f"(default: {default_text})")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m popsan_lite", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train", help="train an actor with TD3, DDPG, SAC or PPO into a run folder")
    p.add_argument("--algo", choices=ALGOS, default="td3")
    p.add_argument("--actor", choices=ACTORS, default="popsan")
    p.add_argument("--out", required=True, help="run folder (config.json, progress.csv, checkpoints, curve.png)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_config_options(p)

    p = sub.add_parser("evaluate", help="mean and std return of a run's deterministic policy (JSON)")
    p.add_argument("run_dir")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=None, help="evaluation seed (default: the run's seed)")

    p = sub.add_parser("quickstart", help="train PopSAN-TD3 on a small task in a few minutes (the README's main job)")
    p.add_argument("--out", default="runs/quickstart")
    p.add_argument("--threads", type=int, default=2)

    p = sub.add_parser("loihi", help="float vs simulated-Loihi returns of a PopSAN run on the same episodes (JSON)")
    p.add_argument("run_dir")
    p.add_argument("--episodes", type=int, default=10)
    for flag, text in (("quantize", "8-bit weights and integer threshold"), ("integer-decay", "12-bit multiply-and-shift decays"),
                       ("bit-widths", "24-bit current and voltage"), ("delays", "one step of delay per layer"),
                       ("integer-encoder", "int(A*100) integer encoder"), ("stagger", "start each layer one step later")):
        p.add_argument(f"--{flag}", action=argparse.BooleanOptionalAction, default=True, help=f"simulate {text}")

    p = sub.add_parser("energy", help="Table-3-style energy per inference: the paper's measurements and modelled rows")
    p.add_argument("run_dir")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--json", action="store_true", help="print the full report as JSON instead of the table")

    p = sub.add_parser("convert", help="DNN-to-SNN conversion of a --actor popmlp run, factor by grid search (JSON)")
    p.add_argument("run_dir")
    p.add_argument("--timesteps", type=int, default=5)
    p.add_argument("--reset", choices=("hard", "soft"), default="hard")
    p.add_argument("--episodes", type=int, default=10)

    p = sub.add_parser("report", help="Table-2-style table (CSV, Markdown) and Fig. 3-5-style curves from run folders")
    p.add_argument("runs_dir")
    p.add_argument("--out", required=True)
    p.add_argument("--smooth", type=int, default=3, help="moving-average window of the curves")

    p = sub.add_parser("export-nir", help="write a PopSAN run's spiking layers as a NIR graph")
    p.add_argument("run_dir")
    p.add_argument("out")

    p = sub.add_parser("bench", help="benchmarks (print JSON): learn, speed")
    p.add_argument("which", choices=("learn", "speed"))
    p.add_argument("--out", default="runs/bench")
    p.add_argument("--quick", action="store_true", help="tiny budgets: checks that the benchmark runs")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--only", nargs="*", default=None, help="learn: restrict to ALGO-ACTOR-ENV keys")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "train":
            from .train import train
            values = {f.name: getattr(args, f.name) for f in dataclasses.fields(TrainConfig)
                      if hasattr(args, f.name) and f.name not in ("algo", "actor")}
            if values.get("hidden") is not None:
                values["hidden"] = tuple(values["hidden"])
            if args.resume:
                summary = train(None, args.out, resume=True, progress=not args.quiet, steps=values.get("steps"))
            else:
                cfg = make_config(args.algo, args.actor, values.pop("env") or "Pendulum-v1", **values)
                summary = train(cfg, args.out, progress=not args.quiet)
            print(json.dumps(summary, indent=2))
        elif args.command == "evaluate":
            from .train import evaluate_run
            if args.episodes < 1:
                raise UsageError(f"--episodes must be at least 1, got {args.episodes}")
            print(json.dumps(evaluate_run(args.run_dir, args.episodes, args.seed), indent=2))
        elif args.command == "quickstart":
            from .quickstart import quickstart
            return quickstart(args.out, threads=args.threads)
        elif args.command in ("loihi", "energy", "convert") and args.episodes < 1:
            raise UsageError(f"--episodes must be at least 1, got {args.episodes}")
        elif args.command == "loihi":
            from .loihi import LoihiOptions, loihi_report
            opts = LoihiOptions(args.quantize, args.integer_decay, args.bit_widths, args.delays,
                                args.integer_encoder, args.stagger)
            print(json.dumps(loihi_report(args.run_dir, args.episodes, opts), indent=2))
        elif args.command == "energy":
            from .energy import energy_report, format_table
            report = energy_report(args.run_dir, args.episodes)
            print(json.dumps(report, indent=2) if args.json else format_table(report) + "\n\n" + report["what_the_model_can_and_cannot_say"])
        elif args.command == "convert":
            from .conversion import convert_run
            if args.timesteps < 1:
                raise UsageError(f"--timesteps must be at least 1, got {args.timesteps}")
            print(json.dumps(convert_run(args.run_dir, args.timesteps, args.reset, args.episodes), indent=2))
        elif args.command == "report":
            from .report import write_report
            print(json.dumps(write_report(args.runs_dir, args.out, args.smooth), indent=2))
        elif args.command == "export-nir":
            from .nir_export import export_nir
            from .train import load_popsan
            _, _, net, _, _ = load_popsan(args.run_dir)
            print(json.dumps({"written": str(export_nir(net, args.out)), "layers": len(net.snn.layers),
                              "host": "population encoder and decoder stay on the host (graph metadata 'popsan_lite')"}))
        elif args.command == "bench":
            from . import bench
            result = bench.learn(args.out, quick=args.quick, only=args.only, threads=args.threads) if args.which == "learn" \
                else bench.speed(quick=args.quick)
            print(json.dumps(result, indent=2))
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\ninterrupted; a run continues from its last checkpoint with --resume", file=sys.stderr)
        return 130
    return 0
