"""Shared pieces of the experiment command lines: one-line errors, parsing, versions."""

from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
from collections.abc import Callable
from importlib import metadata
from typing import Any, NoReturn


class UsageError(ValueError):
    """Bad input from the command line: reported in one line, exit status 2."""


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are a single line on stderr and exit status 2."""

    def error(self, message: str) -> NoReturn:
        fail(message, prog=self.prog)


def fail(message: str, prog: str | None = None) -> NoReturn:
    print(f"{prog or sys.argv[0]}: error: {message}".replace("\n", " "), file=sys.stderr)
    raise SystemExit(2)


def float_tuple(n: int, name: str):
    """An argparse type: ``n`` comma-separated floats, e.g. ``0.5,0.5``."""

    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be {n} comma-separated numbers, "
                                             f"got {text!r}") from None
        if len(values) != n or not all(v == v and abs(v) != float("inf") for v in values):
            raise argparse.ArgumentTypeError(f"{name} must be {n} comma-separated finite "
                                             f"numbers, got {text!r}")
        return values

    return parse


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {value}")
    return value


def run_record(experiment: str, cfg: Any, preset: Any, qdsega: Any, seed: int,
               **task_sections: Any) -> dict[str, Any]:
    """The ``config.json`` of a run: experiment arguments, the preset and its reasons, the
    algorithm's and the task's configuration, the seed and the package versions."""
    from qdsega.config import to_dict

    return {
        "experiment": experiment,
        "experiment_config": to_dict(cfg),
        "preset": {"name": preset.name, "summary": preset.summary, "reasons": preset.reasons},
        "qdsega": to_dict(qdsega),
        "ga": to_dict(preset.ga),
        **{k: (to_dict(v) if dataclasses.is_dataclass(v) else v) for k, v in task_sections.items()},
        "seed": seed,
        "versions": versions(),
    }


def print_configuration(header: str, reasons: dict[str, str], sections: dict[str, Any]) -> None:
    """The run's header and every configuration section, one field a line, with reasons."""
    from qdsega.config import format_description

    print(header)
    for name, config in sections.items():
        print(format_description(config, reasons, name))


def run_and_report(run: Any, *, resume: bool, stop_after: int | None, quiet: bool,
                   make_figures: Callable[[], Any], report_at: set[int],
                   format_row: Callable[[dict[str, Any]], str]) -> int:
    """Run to the end (or ``stop_after``), draw the figures, print the chosen generations."""
    rows = run.run(resume=resume, stop_after=stop_after)
    if stop_after is not None and len(rows) < run.n_generations:
        return 0
    make_figures()
    if not quiet:
        for row in rows:
            if int(row["generation"]) in report_at:
                print(f"  generation {int(row['generation']):3d} ({row['phase']}): "
                      + format_row(row))
    return 0


def versions() -> dict[str, str]:
    """Versions of Python and of the packages a result depends on."""
    out = {"python": platform.python_version(), "machine": platform.machine()}
    for name in ("qdsega", "numpy", "numba", "mujoco", "dm-control"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out
