"""Command line: ``python -m popsan_lite {train,evaluate,quickstart,loihi,energy,convert,report,export-nir,bench}``.

Every field of ``TrainConfig`` is a ``train`` option (``--actor-lr``, ``--in-pop``, ...), and
``train --algo A --actor B --env E --help`` shows each with the value it resolves to for that
algorithm, actor and task. Mistakes (an unknown task, a discrete action space, an invalid option,
an option the algorithm does not use) end with one sentence on stderr and exit status 2, never
a traceback.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
import typing
from pathlib import Path

from .neuromorphic.energy import BACKENDS as ENERGY_BACKENDS
from .rl.config import FIELDS, PRESETS, TrainConfig, UsageError, flag, make_config
from .rl.policy import POLICIES

PROG = "python -m popsan_lite"


class Parser(argparse.ArgumentParser):
    """argparse, with its errors as one sentence (no usage dump) and exit status 2."""

    def error(self, message):
        self.exit(2, f"error: {message}; see `{self.prog} --help`\n")


def _resolved_for_help(argv) -> TrainConfig:
    """The config that ``--algo/--actor/--env`` on this command line resolve to (for ``--help``)."""
    pre = Parser(add_help=False)
    for name in ("algo", "actor", "env"):
        pre.add_argument(flag(name), default=FIELDS[name].default)
    try:
        known, _ = pre.parse_known_args(argv)
        return TrainConfig(algo=known.algo, actor=known.actor, env=known.env)
    except (UsageError, SystemExit):  # the real parser reports the mistake
        return TrainConfig()


def add_config_options(parser: argparse.ArgumentParser, resolved: TrainConfig) -> None:
    """One ``--option`` per config field, its help showing the value resolved for ``resolved``."""
    hints = typing.get_type_hints(TrainConfig)
    for f in dataclasses.fields(TrainConfig):
        meta = f.metadata
        if not meta["cli"]:
            continue
        name, kind = f.name, hints[f.name]
        kind = next((a for a in typing.get_args(kind) if a is not type(None)), kind)
        if resolved.uses(name):
            value = getattr(resolved, name)
            shown = " ".join(map(str, value)) if name == "hidden" else value
            text = f"{meta['help']} (default for {resolved.algo}/{resolved.actor}: {shown})"
        else:
            text = f"{meta['help']} (not used by {resolved.algo} with the {resolved.actor} actor: {meta['why']})"
        text = text.replace("%", "%%")
        kwargs = {"default": None, "help": text}
        if meta["choices"]:
            kwargs["choices"] = meta["choices"]
        if kind is bool:
            parser.add_argument(flag(name), action=argparse.BooleanOptionalAction, **kwargs)
        elif name == "hidden":
            parser.add_argument(flag(name), type=int, nargs="+", metavar="SIZE", **kwargs)
        else:
            parser.add_argument(flag(name), type=kind, **kwargs)


def add_policy_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", choices=POLICIES, default="best",
                        help="best: the actor at the run's best evaluation (best_policy.pt, as the authors deployed); "
                             "final: the actor at its last evaluation (policy.pt) (default: best)")


def add_encoder_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--encoder", choices=("deterministic", "probabilistic"), default="deterministic",
                        help="the deployed encoder: deterministic (the chip's integer IF encoder, as the authors deployed "
                             "every policy, also those trained with probabilistic encoding) or probabilistic "
                             "(Bernoulli spikes) (default: deterministic)")


def add_episodes_option(parser: argparse.ArgumentParser, default: int) -> None:
    parser.add_argument("--episodes", type=int, default=default, help=f"evaluation episodes (default: {default})")


def build_parser(argv=None) -> argparse.ArgumentParser:
    parser = Parser(prog=PROG, description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train", help="train an actor with TD3, DDPG, SAC or PPO into a run folder")
    p.add_argument("--out", required=True, help="run folder (config.json, progress.csv, metrics.csv, checkpoints, curve.png)")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its last checkpoint; only --steps (to extend it), "
                        "--threads, --device and --metrics-every may be given with it")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--preset", choices=sorted(PRESETS), default=None,
                   help="a named option set that explicit options override: ppo_reference = the authors' PPO schedule "
                        "(10M environment steps, 1,000-step rollouts, evaluation every 100k environment steps)")
    p.add_argument("--tensorboard", action="store_true",
                   help="also log metrics and evaluations to OUT/tensorboard (needs the tensorboard extra)")
    add_config_options(p, _resolved_for_help(argv if argv is not None else sys.argv[1:]))

    p = sub.add_parser("evaluate", help="mean and std return of a run's deterministic policy (JSON)")
    p.add_argument("run_dir")
    add_episodes_option(p, 10)
    p.add_argument("--seed", type=int, default=None, help="evaluation seed (default: the run's seed)")
    add_policy_option(p)

    p = sub.add_parser("quickstart", help="train PopSAN-TD3 on a small task in a few minutes (the README's main job)")
    p.add_argument("--out", default="runs/quickstart")
    p.add_argument("--threads", type=int, default=2)

    p = sub.add_parser("loihi", help="float vs simulated-Loihi returns of a PopSAN run on the same episodes (JSON)")
    p.add_argument("run_dir")
    add_episodes_option(p, 10)
    add_policy_option(p)
    add_encoder_option(p)
    for name, text in (("quantize", "8-bit weights and integer threshold"), ("integer-decay", "12-bit multiply-and-shift decays"),
                       ("bit-widths", "24-bit current and voltage"), ("delays", "one step of delay per layer"),
                       ("integer-encoder", "int(A*100) integer encoder"), ("stagger", "start each layer one step later")):
        p.add_argument(f"--{name}", action=argparse.BooleanOptionalAction, default=True, help=f"simulate {text}")

    p = sub.add_parser("energy", help="energy per inference in the layout of the paper's Table 2: measured and modelled rows")
    p.add_argument("run_dir")
    add_episodes_option(p, 3)
    add_policy_option(p)
    add_encoder_option(p)
    p.add_argument("--backend", choices=ENERGY_BACKENDS, default="opcount",
                   help="opcount: operation counts x published per-operation energies (default); sanafe: also "
                        "SANA-FE's Loihi model (energy by category and chip time per inference; needs the optional, "
                        'GPL-3 sanafe package: pip install "popsan_lite[sanafe]")')
    p.add_argument("--inferences", type=int, default=None,
                   help="with --backend sanafe: how many of the episodes' inferences SANA-FE simulates, evenly "
                        "spaced (default: all; about 40 ms each for HalfCheetah on one core)")
    p.add_argument("--json", action="store_true", help="print the full report as JSON instead of the table")

    p = sub.add_parser("convert", help="DNN-to-SNN conversion of a --actor popmlp run, factor by grid search (JSON)")
    p.add_argument("run_dir")
    p.add_argument("--timesteps", type=int, default=5)
    p.add_argument("--reset", choices=("hard", "soft"), default="hard")
    add_episodes_option(p, 10)
    add_policy_option(p)

    p = sub.add_parser("report", help="Table 1 (CSV, Markdown) and Fig. 3-5-style curves from run folders")
    p.add_argument("runs_dir")
    p.add_argument("--out", required=True)
    p.add_argument("--smooth", type=int, default=3, help="moving-average window of the curves")

    p = sub.add_parser("export-nir", help="write a PopSAN run's spiking layers as a NIR graph (time in seconds)")
    p.add_argument("run_dir")
    p.add_argument("out")
    p.add_argument("--dt", type=float, default=1e-4,
                   help="seconds per PopSAN timestep; time constants are written for it (default: 1e-4, snnTorch's)")
    add_policy_option(p)

    p = sub.add_parser("sweep", help="run a grid of training runs (a shipped spec or a TOML file) and report it")
    p.add_argument("spec", nargs="?", help="a shipped spec name (see --list) or the path of a TOML spec")
    p.add_argument("--out", help="the sweep folder: one run folder per grid point, logs/, report/")
    p.add_argument("--list", action="store_true", help="list the shipped specs")
    p.add_argument("--dry-run", action="store_true", help="list every run, its folder and state, and the cost left")
    p.add_argument("--backend", choices=("local", "ray", "slurm"), default="local",
                   help="local: a process pool here (default); ray: Ray tasks; slurm: a submitit job array")
    p.add_argument("--workers", type=int, default=2, help="local: parallel runs; ray without --address: local CPUs (default: 2)")
    p.add_argument("--threads", type=int, default=1, help="torch threads of every run (default: 1)")
    p.add_argument("--device", default=None, help="torch device of every run (default: each run's own, cpu)")
    p.add_argument("--cpus-per-run", type=float, default=1, help="ray / slurm: CPUs per run (default: 1)")
    p.add_argument("--gpus-per-run", type=float, default=0, help="ray: fractional GPUs per run; slurm: GPUs per job (default: 0)")
    p.add_argument("--address", default=None, help="ray: the cluster to join (default: RAY_ADDRESS, else a local cluster)")
    p.add_argument("--partition", default=None, help="slurm: the partition")
    p.add_argument("--time-min", type=int, default=240, help="slurm: time limit per job in minutes; jobs requeue and resume (default: 240)")
    p.add_argument("--parallelism", type=int, default=64, help="slurm: slurm_array_parallelism (default: 64)")
    p.add_argument("--slurm-local", action="store_true", help="slurm: run the job array with submitit's local executor (testing)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser("rollout", help="render an evaluation episode of one or more runs (side by side) as a GIF")
    p.add_argument("run_dir", nargs="+")
    p.add_argument("--out", required=True, help="the GIF to write")
    add_policy_option(p)
    p.add_argument("--loihi", action="store_true", help="act through the simulated Loihi chip (PopSAN runs)")
    p.add_argument("--episode", type=int, default=0, help="which evaluation episode (its seed) (default: 0)")
    p.add_argument("--steps", type=int, default=300, help="at most this many steps (default: 300)")
    p.add_argument("--size", type=int, default=240, help="frame width in pixels (default: 240)")

    p = sub.add_parser("site", help="build the course site (Sphinx + myst-nb): README, notebooks, course guide, results")
    p.add_argument("--out", default="notebooks/_build/site", help="the site folder (default: notebooks/_build/site)")
    p.add_argument("--smoke", action="store_true", help="execute the notebooks at smoke budgets (minutes; default: teaching budgets)")
    p.add_argument("--executed", default=None, help="a folder of already executed notebooks to render instead")

    p = sub.add_parser("bench", help="benchmarks (print JSON): learn, speed")
    p.add_argument("which", choices=("learn", "speed"))
    p.add_argument("--out", default="runs/bench")
    p.add_argument("--quick", action="store_true", help="tiny budgets: checks that the benchmark runs")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--only", nargs="*", default=None, help="learn: restrict to ALGO-ACTOR-ENV keys")
    return parser


def run_train(args, argv) -> dict:
    from .rl.train import train

    given = {name: getattr(args, name) for name, f in FIELDS.items()
             if f.metadata["cli"] and getattr(args, name, None) is not None}
    if "hidden" in given:
        given["hidden"] = tuple(given["hidden"])
    if args.preset:
        given = {**PRESETS[args.preset], **given}
    command = " ".join([PROG, shlex.join(argv)])
    if args.resume:
        return train(None, args.out, resume=True, progress=not args.quiet, changes=given,
                     tensorboard=args.tensorboard)
    cfg = make_config(given.pop("algo", "td3"), given.pop("actor", "popsan"), given.pop("env", "Pendulum-v1"), **given)
    return train(cfg, args.out, progress=not args.quiet, tensorboard=args.tensorboard, command=command)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser(argv).parse_args(argv)
    except SystemExit as exc:  # --help, or a malformed command line (reported by Parser.error)
        return int(exc.code or 0)
    try:
        if getattr(args, "episodes", 1) < 1:
            raise UsageError(f"--episodes must be at least 1, got {args.episodes}")
        if args.command == "train":
            print(json.dumps(run_train(args, argv), indent=2))
        elif args.command == "quickstart":
            from .quickstart import quickstart
            return quickstart(args.out, threads=args.threads)
        elif args.command == "report":
            from .study.report import write_report
            print(json.dumps(write_report(args.runs_dir, args.out, args.smooth), indent=2))
        elif args.command == "sweep":
            from .study import sweep
            if args.list:
                for name, text in sweep.list_specs().items():
                    print(f"{name:20s} {text}")
                return 0
            if not args.spec or not args.out:
                raise UsageError("sweep needs a SPEC and --out DIR (or --list to see the shipped specs)")
            if args.dry_run:
                print(sweep.format_dry_run(sweep.dry_run(sweep.load_spec(args.spec), Path(args.out))))
                return 0
            opts = sweep.SweepOptions(
                backend=args.backend, workers=args.workers, threads=args.threads, progress=not args.quiet,
                cpus_per_run=args.cpus_per_run, gpus_per_run=args.gpus_per_run, address=args.address,
                partition=args.partition, time_min=args.time_min, parallelism=args.parallelism,
                slurm_local=args.slurm_local, device=args.device)
            summary = sweep.sweep(args.spec, args.out, opts)
            print(sweep.format_summary(summary))
            return 1 if summary["failed"] else 0
        elif args.command == "site":
            from .site import build_site
            print(json.dumps(build_site(args.out, args.smoke, args.executed), indent=2))
        elif args.command == "bench":
            from .study import bench
            result = bench.learn(args.out, quick=args.quick, only=args.only, threads=args.threads) \
                if args.which == "learn" else bench.speed(quick=args.quick)
            print(json.dumps(result, indent=2))
        else:
            from . import commands
            from .neuromorphic.energy import format_table
            from .neuromorphic.loihi import LoihiOptions
            if args.command == "evaluate":
                print(json.dumps(commands.evaluate_run(args.run_dir, args.episodes, args.seed, args.policy), indent=2))
            elif args.command == "loihi":
                opts = LoihiOptions(args.quantize, args.integer_decay, args.bit_widths, args.delays,
                                    args.integer_encoder, args.stagger)
                print(json.dumps(commands.loihi_report(args.run_dir, args.episodes, opts, args.policy, args.encoder), indent=2))
            elif args.command == "energy":
                report = commands.energy_report(args.run_dir, args.episodes, policy=args.policy, encoder=args.encoder,
                                                backend=args.backend, inferences=args.inferences)
                print(json.dumps(report, indent=2) if args.json
                      else format_table(report) + "\n\n" + report["what_the_model_can_and_cannot_say"])
            elif args.command == "convert":
                if args.timesteps < 1:
                    raise UsageError(f"--timesteps must be at least 1, got {args.timesteps}")
                print(json.dumps(commands.convert_run(args.run_dir, args.timesteps, args.reset, args.episodes,
                                                      policy=args.policy), indent=2))
            elif args.command == "rollout":
                print(json.dumps(commands.render_rollout(args.run_dir, args.out, args.policy, args.loihi, args.episode,
                                                         args.steps, args.size)))
            elif args.command == "export-nir":
                print(json.dumps(commands.export_nir_run(args.run_dir, args.out, args.policy, args.dt)))
    except UsageError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\ninterrupted; a run continues from its last checkpoint with --resume", file=sys.stderr)
        return 130
    return 0
