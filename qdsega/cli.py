"""Shared pieces of the experiment command lines: one-line errors, parsing, versions."""

from __future__ import annotations

import argparse
import dataclasses
import math
import platform
import re
import sys
from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any, NoReturn

#: Bounds of the counts a command line takes. The compiled loops count in int64 (trials x
#: steps, visits), so every bound is far inside what they hold; each is also a sane limit
#: (1000 x the paper's largest), so a typo cannot start a run that never ends.
MAX_TRIALS = 10_000_000  # per generation; the paper: 1000 (arm), 10000 (legged)
MAX_GENERATIONS = 100_000  # per phase; the paper: 30 + 20 (arm), 100 + 100 (legged)
MAX_SEED = 2**63 - 1  # what an int64 holds

# Numbers are ASCII: Python's int() and float() also read other scripts' digits ("\u0661",
# "\uff10.5") and "1_000"; a command line here takes only 0-9, sign, point and exponent.
_INT = re.compile(r"[+-]?[0-9]+")
_FLOAT = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?")


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are a single line on stderr and exit status 2.

    A value that starts with a minus sign and a digit (``--new-goal -0.3,0.9``) is taken as
    the option's value, not as an option: argparse alone reads only a lone negative number
    (``-0.3``) so, and refuses a list of them without ``=``.
    """

    def error(self, message: str) -> NoReturn:
        fail(message, prog=self.prog)

    def parse_known_args(self, args: Sequence[str] | None = None,
                         namespace: argparse.Namespace | None = None):
        args = list(sys.argv[1:] if args is None else args)
        takes_value = {s for a in self._actions if a.option_strings and a.nargs is None
                       for s in a.option_strings}
        joined: list[str] = []
        i = 0
        while i < len(args):
            if (args[i] in takes_value and i + 1 < len(args)
                    and re.match(r"-\.?[0-9]", args[i + 1])):
                joined.append(f"{args[i]}={args[i + 1]}")
                i += 2
            else:
                joined.append(args[i])
                i += 1
        return super().parse_known_args(joined, namespace)


def fail(message: str, prog: str | None = None) -> NoReturn:
    print(f"{prog or sys.argv[0]}: error: {message}".replace("\n", " "), file=sys.stderr)
    raise SystemExit(2)


def ascii_int(text: str) -> int:
    """An integer written in ASCII digits (an optional sign); raises ValueError otherwise."""
    if not _INT.fullmatch(text.strip()):
        raise ValueError(f"expected an integer in the digits 0-9, got {text!r}")
    return int(text)


def ascii_float(text: str) -> float:
    """A finite number written in ASCII (``-0.3``, ``1e-2``); raises ValueError otherwise."""
    value = float(text) if _FLOAT.fullmatch(text.strip()) else math.nan
    if not math.isfinite(value):
        raise ValueError(f"expected a finite number in the digits 0-9, got {text!r}")
    return value


def float_tuple(n: int, name: str):
    """An argparse type: ``n`` comma-separated finite numbers, e.g. ``0.5,0.5``."""

    def parse(text: str) -> tuple[float, ...]:
        parts = text.split(",")
        try:
            values = tuple(ascii_float(v) for v in parts)
        except ValueError:
            values = ()
        if len(values) != n:
            raise argparse.ArgumentTypeError(f"{name} must be {n} comma-separated finite "
                                             f"numbers in the digits 0-9, got {text!r}")
        return values

    return parse


def bounded_int(low: int, high: int):
    """An argparse type: an integer ``low <= n <= high`` in ASCII digits."""

    def parse(text: str) -> int:
        try:
            value = ascii_int(text)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"expected an integer from {low} to {high}, "
                                             f"got {text}")
        return value

    return parse


seed_int = bounded_int(0, MAX_SEED)
trials_int = bounded_int(1, MAX_TRIALS)
generations_before_int = bounded_int(1, MAX_GENERATIONS)
generations_after_int = bounded_int(0, MAX_GENERATIONS)


def add_schedule_arguments(p: argparse.ArgumentParser, default: Any, *, preset_trials: int,
                           minimal_models: dict[str, Any], minimal_default: str) -> None:
    """``--generations-before``, ``--generations-after``, ``--trials`` and ``--minimal-model``
    of an experiment, their defaults from its config dataclass ``default`` (``--trials``:
    the preset's, ``preset_trials`` in the default preset)."""
    p.add_argument("--generations-before", type=generations_before_int,
                   default=default.generations_before,
                   help=f"1 to {MAX_GENERATIONS} (default {default.generations_before})")
    p.add_argument("--generations-after", type=generations_after_int,
                   default=default.generations_after,
                   help=f"0 to {MAX_GENERATIONS} (default {default.generations_after})")
    p.add_argument("--trials", type=trials_int, default=None,
                   help=f"trials per generation, 1 to {MAX_TRIALS} (default: the preset's, "
                        f"{preset_trials} in the default preset)")
    p.add_argument("--minimal-model", choices=tuple(minimal_models), default=minimal_default,
                   help="the minimal backend's constants: " + "; ".join(
                       f"{k}: {v.source}" for k, v in minimal_models.items()))


def add_override_argument(p: argparse.ArgumentParser) -> None:
    """``--override SECTION.FIELD=VALUE`` (repeatable): a variant of ``--preset``."""
    p.add_argument("--override", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                   help="change one field of the preset (repeatable), e.g. ga.elite=20: the "
                        "run's preset is then named after its changes, e.g. "
                        "selective+ga.elite=20 (give the same overrides to --resume it)")


def apply_overrides(presets: dict[str, Any], name: str, overrides: list[str]) -> str:
    """Registers ``presets[name]`` with ``overrides`` applied (``config.override_preset``)
    and returns the variant's name (``name`` itself without overrides).

    Raises:
        ValueError: an unknown preset, section or field, or a value the configs refuse.
    """
    from qdsega.config import override_preset, parse_override

    if name not in presets:
        raise ValueError(f"unknown preset {name!r}; known: {', '.join(presets)}")
    base = presets[name]
    variant = override_preset(base, [parse_override(o, base) for o in overrides])
    presets[variant.name] = variant
    return variant.name


def apply_overrides_apart_speed(presets: dict[str, Any], name: str, overrides: list[str],
                                speed_only: tuple[str, ...]) -> tuple[str, tuple[str, ...]]:
    """``apply_overrides`` of all but the ``--override`` texts of speed-only physics settings
    (fields of the ``physics`` section named in ``speed_only``: they change how fast a run
    goes and nothing it computes, so they name no variant and a run resumes under others);
    returns the variant's name and those texts, checked (``speed_settings``) for
    ``build_run`` to apply.

    Raises:
        ValueError: as ``apply_overrides``, or a speed-only value the physics refuses to parse.
    """
    names = {f"physics.{f}" for f in speed_only}
    speed = tuple(o for o in overrides if o.partition("=")[0] in names)
    variant = apply_overrides(presets, name, [o for o in overrides if o not in speed])
    speed_settings(speed, presets[variant], speed_only)
    return variant, speed


def speed_only_paths(speed_only: tuple[str, ...]) -> tuple[str, ...]:
    """``Run.speed_only`` of an experiment whose physics has the speed-only fields
    ``speed_only``: those fields, and the record of their overrides
    (``experiment_config.speed_overrides``)."""
    return (*(f"physics.{name}" for name in speed_only), "experiment_config.speed_overrides")


def speed_settings(overrides: tuple[str, ...], preset: Any, speed_only: tuple[str, ...]
                   ) -> dict[str, Any]:
    """``{field: value}`` of speed-only ``physics.FIELD=VALUE`` overrides, parsed as the
    fields of ``preset``'s physics section.

    Raises:
        ValueError: one is not of a setting in ``speed_only``, or not a value of it.
    """
    from qdsega.config import parse_override

    out = {}
    for text in overrides:
        section, name, value = parse_override(text, preset)
        if section != "physics" or name not in speed_only:
            raise ValueError(f"{text!r} is not of a speed-only physics setting "
                             f"({', '.join(speed_only)})")
        out[name] = value
    return out


def check_physics_section(preset: Any, backend: str, speed_overrides: tuple[str, ...] = ()
                          ) -> None:
    """A preset's ``physics`` section (``--override physics.FIELD=VALUE``, speed-only ones
    in ``speed_overrides`` included) sets the MuJoCo backend: changed on another backend,
    it would change nothing.

    Raises:
        ValueError: the section differs from its defaults, or there are speed overrides,
            and ``backend`` is not physics.
    """
    if backend != "physics" and (speed_overrides
                                 or preset.physics != type(preset.physics)()):
        raise ValueError("the physics section sets the MuJoCo backend: overrides of it need "
                         "--backend physics")


def out_dir(text: str) -> Path:
    """An argparse type: a run directory; the empty string is refused (it would mean '.')."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a directory, got an empty string")
    return Path(text)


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
    """Run to the end (or ``stop_after``), the figures drawn before ``summary.json`` is
    written (so a run killed between them is finished by ``--resume``), then print the
    chosen generations."""
    rows = run.run(resume=resume, stop_after=stop_after, finish=make_figures, quiet=quiet)
    if len(rows) < run.n_generations:
        return 0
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
