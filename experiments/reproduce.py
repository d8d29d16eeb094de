"""Reproduce the paper's experiments: every run a task of a resumable sweep on Dask, then a report.

    python -m experiments.reproduce --out runs/reproduce
    python -m experiments.reproduce --backend both --seeds 0-9 --out runs/both --workers 2
    python -m experiments.reproduce --backend physics --out runs/phys --scheduler tcp://host:8786

Every run (robot x case x preset x seed x backend) is one task on Dask distributed: a
``LocalCluster`` of ``--workers`` processes (one a core by default, one thread each), or the
cluster of ``--scheduler`` (the same code). Each run is a plain experiment run in
``OUT/ROBOT/BACKEND/PRESET[/CASE]/seedN``, the files ``experiments.arm_environment_change``
or ``experiments.legged_leg_failure`` write by hand with the same options (``sweep.json``
has each run's command). An arm orbit-change run takes its generations before the change
from the goal-change run of the same seed (``--from``: the same generations, file for
file), so the arm's goal run is two tasks: to the change, then on to the end, beside the
orbit run.

A finished run is kept and skipped; an unfinished one resumes from its checkpoint. Kill
the sweep (Ctrl-C, or its whole process group) and start it again: nothing is lost but the
generations that were running. Then ``report.md`` is written from the runs' files alone
(``python -m experiments.report --out OUT`` rebuilds it): the paper's claims, seed by seed
and with 95 % intervals, per backend and preset; the figures; provenance.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from experiments import arm_environment_change as arm
from experiments import dask_sweep
from experiments import legged_leg_failure as legged
from qdsega.cli import (
    MAX_SEED,
    MAX_TRIALS,
    OneLineParser,
    ascii_int,
    bounded_int,
    fail,
    out_dir,
    trials_int,
)
from qdsega.io import read_json, write_json
from qdsega.rundir import (
    CONFIG,
    RunDirError,
    check_writable,
    same_configuration,
)
from qdsega.tasks.arm.config import PRESETS as ARM_PRESETS
from qdsega.tasks.legged.presets import PRESETS as LEGGED_PRESETS

ARM_CASES = ("goal", "orbit")
EXPERIMENTS = ("arm", "legged")
BACKENDS = ("minimal", "physics")
MAX_SEEDS = 1000  # seeds in one sweep
MAX_WORKERS = 1024
SWEEP = "sweep.json"  # the sweep's plan: every run, its options and its command
#: the main job's presets: the paper's literal reading and its variant
DEFAULT_PRESETS = ("paper", "selective")


@dataclass(frozen=True)
class Scale:
    """The generations and trials of every run of a sweep (``None``: the experiment's own
    defaults, the paper's)."""

    name: str
    arm: tuple[int, int, int] | None  # generations before, after the change; trials
    legged: tuple[int, int, int] | None
    reason: str

    def options(self, experiment: str) -> list[str]:
        counts = self.arm if experiment == "arm" else self.legged
        if counts is None:
            return []
        before, after, trials = counts
        return ["--generations-before", str(before), "--generations-after", str(after),
                "--trials", str(trials)]


SCALES = {s.name: s for s in (
    Scale("paper", None, None, "the paper's schedules: 30 + 20 x 1000 (arm), 100 + 100 x "
          "10000 (legged)"),
    Scale("smoke", (3, 2, 40), (3, 2, 150), "minutes: every path of the sweep and the "
          "report, on both backends; the claims mean nothing at this size"),
)}


@dataclass(frozen=True)
class SweepRun:
    """One run of the sweep: which experiment, backend, preset, case and seed, and the
    options of its scale."""

    experiment: str  # "arm" | "legged"
    backend: str
    preset: str
    seed: int
    case: str = ""  # the arm's: "goal" | "orbit"
    options: tuple[str, ...] = ()  # the scale's (and --trials') options

    @property
    def path(self) -> str:
        """Its directory under the sweep's OUT (also its task's name)."""
        parts = [self.experiment, self.backend, self.preset, self.case, f"seed{self.seed}"]
        return "/".join(p for p in parts if p)

    def argv(self) -> list[str]:
        """The experiment's options of this run, without ``--out``."""
        case = ["--case", self.case] if self.case else []
        return [*case, "--backend", self.backend, "--preset", self.preset, "--seed",
                str(self.seed), *self.options]

    def command(self) -> str:
        """The command that makes this run by hand, OUT standing for the sweep's --out."""
        module = arm if self.experiment == "arm" else legged
        return " ".join(["python", "-m", module.__name__, *self.argv(), "--out",
                         f"OUT/{self.path}"])

    def differs_from(self, path: Path) -> str:
        """What of the run in ``path`` (its ``config.json``) is not this run's configuration
        ("" if nothing): another option, or a configuration this code would not make (e.g.
        a run of an older version of a physics model's settings). A sweep must neither
        keep nor resume such a run."""
        module = arm if self.experiment == "arm" else legged
        args = module.parser().parse_args([*self.argv(), "--out", str(path)])
        theirs = read_json(path / CONFIG)
        for key in ("case", "seed", "backend", "preset", "generations_before",
                    "generations_after", "trials"):  # the options a sweep sets
            mine, other = getattr(args, key, None), theirs["experiment_config"].get(key)
            if key in theirs["experiment_config"] and hasattr(args, key) and mine != other:
                return f"{key} {other} (this sweep: {mine})"
        run = module.build_run(module.config_from_args(args), path)
        ours = run.record
        if same_configuration(theirs, ours, speed_only=run.speed_only,
                              added=run.added_later):
            return ""
        ours = json.loads(json.dumps(ours))  # as config.json holds it: lists, not tuples
        changed = sorted(k for k in set(ours) | set(theirs)
                         if k != "versions" and ours.get(k) != theirs.get(k))
        return f"its {', '.join(changed)} differ from what this code makes"

    def generations(self) -> int:
        """Its generations (from the options, else the experiment's defaults)."""
        opts = dict(zip(self.options[::2], self.options[1::2], strict=True))
        default = (arm.ArmExperimentConfig(case="goal") if self.experiment == "arm"
                   else legged.LeggedExperimentConfig())
        return (int(opts.get("--generations-before", default.generations_before))
                + int(opts.get("--generations-after", default.generations_after)))

    def generations_before(self) -> int:
        opts = dict(zip(self.options[::2], self.options[1::2], strict=True))
        return int(opts.get("--generations-before",
                            arm.ArmExperimentConfig(case="goal").generations_before))


def plan(*, experiments: list[str], backends: list[str], presets: list[str],
         seeds: list[int], scale: Scale, trials: int | None) -> list[SweepRun]:
    """Every run of a sweep, the longest first (legged physics, arm physics, then the
    minimal backend), so the workers stay busy to the end."""
    extra = [] if trials is None else ["--trials", str(trials)]
    runs = []
    for backend in sorted(backends, key=lambda b: b != "physics"):
        for experiment in sorted(experiments, key=lambda e: e != "legged"):
            opts = scale.options(experiment)
            if extra:
                opts = [*opts[:-2], *extra] if "--trials" in opts else [*opts, *extra]
            for preset in presets:
                for seed in seeds:
                    cases = ARM_CASES if experiment == "arm" else ("",)
                    runs += [SweepRun(experiment, backend, preset, seed, case, tuple(opts))
                             for case in cases]
    return runs


def _seeds(text: str) -> list[int]:
    try:
        if "-" in text:
            lo, hi = (ascii_int(v) for v in text.split("-"))
            if not 0 <= lo <= hi:
                raise ValueError
            count = hi - lo + 1
        else:
            values = [ascii_int(v) for v in text.split(",")]
            lo, hi, count = min(values), max(values), len(values)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds look like 0-4 or 0,2,5 (digits 0-9, the "
                                         f"first <= the last); got {text!r}") from None
    if lo < 0 or hi > MAX_SEED or count > MAX_SEEDS:
        raise argparse.ArgumentTypeError(f"seeds must be 0 to 2^63-1, at most {MAX_SEEDS} of "
                                         f"them; got {text!r}")
    return list(range(lo, hi + 1)) if "-" in text else list(dict.fromkeys(values))


def _names(allowed: tuple[str, ...] | list[str], what: str):
    def parse(text: str) -> list[str]:
        names = list(dict.fromkeys(v for v in text.split(",") if v))
        if not names or any(n not in allowed for n in names):
            raise argparse.ArgumentTypeError(f"{what} are {', '.join(allowed)}; got {text!r}")
        return names
    return parse


def _backends(text: str) -> list[str]:
    return list(BACKENDS) if text == "both" else _names(BACKENDS, "backends")(text)


BOTH_PRESETS = [n for n in ARM_PRESETS if n in LEGGED_PRESETS]


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m experiments.reproduce",
                      description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=out_dir, required=True)
    p.add_argument("--backend", type=_backends, default=["minimal"], metavar="{minimal,"
                   "physics,both}", help="minimal (default: the main job, minutes), physics "
                   "(MuJoCo, hours on 2 cores) or both")
    p.add_argument("--seeds", type=_seeds, default=list(range(5)),
                   help=f"e.g. 0-4 (default) or 0,2,5; 0 to 2^63-1, at most {MAX_SEEDS}")
    p.add_argument("--presets", type=_names(BOTH_PRESETS, "presets both robots have"),
                   default=list(DEFAULT_PRESETS),
                   help=f"comma-separated, of {', '.join(BOTH_PRESETS)} (default "
                        f"{','.join(DEFAULT_PRESETS)}: the literal reading and the variant "
                        "the paper's claims are reported with)")
    p.add_argument("--experiments", type=_names(EXPERIMENTS, "experiments"),
                   default=list(EXPERIMENTS),
                   help=f"comma-separated (default {','.join(EXPERIMENTS)})")
    p.add_argument("--scale", choices=tuple(SCALES), default="paper",
                   help="; ".join(f"{s.name}: {s.reason}" for s in SCALES.values()))
    p.add_argument("--trials", type=trials_int, default=None,
                   help=f"trials per generation, 1 to {MAX_TRIALS} (default: the scale's)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=bounded_int(1, MAX_WORKERS), default=None,
                       help=f"processes of the local Dask cluster, 1 to {MAX_WORKERS} "
                            "(default: the CPUs)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="run on an existing Dask cluster (e.g. tcp://host:8786, started "
                            "with `dask scheduler` and `dask worker ADDRESS --nthreads 1`); its "
                            "workers must have qdsega installed and see --out at the same path")
    return p


def record_plan(out: Path, runs: list[SweepRun], known: list[dict]) -> None:
    """Add the runs to ``sweep.json`` (the report's list of runs, with their commands);
    ``known``: the runs of earlier sweeps into the same OUT, which are kept."""
    by_path = {r["path"]: r for r in known}
    for run in runs:
        by_path[run.path] = {"path": run.path, **dataclasses.asdict(run),
                             "options": list(run.options), "command": run.command()}
    write_json(out / SWEEP, {"runs": list(by_path.values())})


def main(argv: list[str] | None = None) -> int:
    from experiments import report

    args = parser().parse_args(argv)
    prog = parser().prog
    if args.out.exists() and not args.out.is_dir():
        fail(f"--out {args.out} is not a directory", prog=prog)
    try:
        check_writable(args.out)
        known = report.read_plan(args.out) if (args.out / SWEEP).exists() else []
    except (RunDirError, ValueError) as err:
        fail(str(err), prog=prog)
    runs = plan(experiments=args.experiments, backends=args.backend, presets=args.presets,
                seeds=args.seeds, scale=SCALES[args.scale], trials=args.trials)
    for run in runs:  # a run of other settings is neither kept nor resumed: refused here
        path = args.out / run.path
        try:
            other = run.differs_from(path) if (path / CONFIG).exists() else ""
        except Exception:  # noqa: BLE001 - unreadable: its run refuses it in one line
            other = ""
        if other:
            fail(f"{path} holds a run of other settings ({other}); choose another --out",
                 prog=prog)
    try:
        client = dask_sweep.open_client(scheduler=args.scheduler,
                             workers=args.workers or os.cpu_count() or 1)
    except (OSError, ValueError, TypeError) as err:  # no scheduler there, a bad address
        fail(f"--scheduler {args.scheduler}: {err}", prog=prog)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
        record_plan(args.out, runs, known)
        link = dask_sweep.dashboard(client)
        n_workers = len(client.scheduler_info()["workers"])
        tasks = dask_sweep.Tasks(client, args.out, runs)
        tasks.start()
        print(f"sweep: {len(runs)} runs ({len(tasks.kept)} finished before, kept) on "
              f"{n_workers} Dask workers" + (f"; dashboard {link}" if link else "")
              + ("; waiting for a worker to join" if not n_workers else ""),
              file=sys.stderr, flush=True)
        failures = dask_sweep.progress(tasks)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted; the finished runs are kept, the same command resumes "
              "the others", file=sys.stderr)
        return 130
    finally:  # also on Ctrl-C: the local workers end with the sweep
        cluster = client.cluster
        client.close()
        if cluster is not None:
            cluster.close()
    try:
        path = report.write_report(args.out)
        print(report.claims_markdown(args.out))
    except Exception as err:  # noqa: BLE001 - the runs are kept; say what broke the report
        fail(f"the runs are done but the report failed ({type(err).__name__}: {err}); "
             f"python -m experiments.report --out {args.out} retries it", prog=prog)
    print(f"report: {path}; runs and figures in {args.out}")
    if failures:
        print(f"{prog}: {len(failures)} run(s) failed (the others are kept): "
              f"{failures[0]}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
