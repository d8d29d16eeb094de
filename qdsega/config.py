"""Configuration of the QDSEGA algorithm: what the paper fixes and what it leaves open.

Every field is a frozen-dataclass field with a docstring-like ``reason`` in its metadata.
Numbers the paper gives are used as given (the task configs fill them in); numbers it
leaves open are set here once, with the reason, and printed with every result
(``describe``). A *preset* is a named set of the open choices (each task's ``config``
module: ``qdsega.tasks.arm.config.PRESETS``, ``qdsega.tasks.legged.presets.PRESETS``).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from typing import Any, Literal

CrossoverKind = Literal["one_point", "uniform"]


def choice(default: Any, reason: str, *, paper: bool = False) -> Any:
    """A dataclass field carrying the reason for its value.

    ``paper=True`` marks a number the paper gives; otherwise the paper leaves it open
    and ``reason`` says why this value was chosen.
    """
    return field(default=default, metadata={"reason": reason, "paper": paper})


@dataclass(frozen=True)
class GAConfig:
    """The simple GA of section 2.9 (selection, crossover, mutation)."""

    population_size: int = choice(200, "paper: 200 individuals (3.1.3, 3.2.3)", paper=True)
    crossover: CrossoverKind = choice("one_point", "task sets it (arm one-point, legs uniform)")
    crossover_prob: float = choice(0.5, "task sets it (arm 0.5, legs 0.2)")
    mutation_prob: float = choice(0.004, "task sets it (arm 0.004, legs 0.001)")
    duplicate_fitness: Literal["full", "split"] = choice(
        "full",
        "how copies of one phenotype enter roulette selection: 'full' = each copy gets its "
        "phenotype's fitness (2.7: they share one fitness); 'split' = the fitness is divided "
        "over the copies",
    )
    evolve: bool = choice(
        True, "False freezes the first (random) population: learning alone on a fixed action "
        "set, a baseline the paper does not have")
    elite: int = choice(
        0, "distinct phenotypes of the highest fitness (6) copied unchanged into the next "
        "generation, one individual each; 0 = the paper's simple GA (2.9), which has none")
    max_lethal_redraws: int = choice(
        1000,
        "a lethal child is replaced by a freshly bred one up to this many times, then by a "
        "copy of a random (viable) parent, so the population keeps its size",
    )

    def __post_init__(self) -> None:
        if self.population_size < 2:
            raise ValueError(f"population_size must be >= 2, got {self.population_size}")
        if self.crossover not in ("one_point", "uniform"):
            raise ValueError(f"crossover must be 'one_point' or 'uniform', got {self.crossover!r}")
        for name in ("crossover_prob", "mutation_prob"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value}")
        if not 0 <= self.elite < self.population_size:
            raise ValueError(f"elite must be in [0, population_size), got {self.elite}")
        if self.elite and not self.evolve:
            raise ValueError("elite needs evolve: a frozen population breeds no children")
        if self.duplicate_fitness not in ("full", "split"):
            raise ValueError(f"duplicate_fitness must be 'full' or 'split', got "
                             f"{self.duplicate_fitness!r}")


@dataclass(frozen=True)
class QDSEGAConfig:
    """Learning dynamics (1) and fitness (2)-(6) of the upper agent."""

    alpha: float = choice(0.5, "paper: learning rate 0.5", paper=True)
    gamma: float = choice(0.9, "paper: discount rate 0.9", paper=True)
    trials_per_generation: int = choice(1000, "task sets it (arm 1000, legs 10000)")
    max_steps_per_trial: int = choice(20, "task sets it: a trial also ends at a step limit")
    temperature: float = choice(
        5.0,
        "Boltzmann temperature, not annealed: rewards are O(100), so T=5 prefers an action "
        "whose Q is 10 higher by e^2 and still explores (prototype: 3-10 work, 30 fails)",
    )
    q_init: float = choice(0.0, "initial Q: 0 = no knowledge; regulates to p in (2)")
    keep_q: bool = choice(
        False,
        "whether Q(s, a) of (state, action) pairs that survive into the next generation keep "
        "their values (True) or every generation's table starts from q_init (False)",
    )
    new_action_q: Literal["q_init", "state_max"] = choice(
        "q_init",
        "with keep_q, the Q of an action new to the table: 'q_init', or 'state_max' = the best "
        "kept value of the state (optimism: under a learned table a new action at q_init is "
        "almost never chosen by the Boltzmann roulette, so the GA could never judge it)",
    )
    new_state_q: Literal["q_init", "table_max", "exterior_max"] = choice(
        "q_init",
        "with keep_q, the Q of every action in an interior state new to the table: "
        "'q_init', or 'table_max' = the best kept value anywhere (optimism: a new action "
        "leads to a new state, whose row at q_init makes the way through it look worse than "
        "any learned path, so the learning never explores past it), or 'exterior_max' = "
        "the best kept value in the same exterior state, one per exterior state (where the "
        "values of exterior states differ by a potential, as under the legged heading term, "
        "the best of a far one would make every new state look better than any path)",
    )
    p: float = choice(0.5, "task sets it: Q' in [p, 1] for Q >= 0 and [0, p) for Q < 0, (2)(3)")
    k_f: float = choice(
        10.0,
        "weight of fit_u in (6): fit_u sums to 1 over ~100 actions, so 10 puts an average "
        "action's fit_u (~0.1) on the scale of fit_Q's spread",
    )
    fitness_weights: Literal["uniform", "ends"] = choice(
        "uniform",
        "w_j in (4): 'uniform' w_j = 1/N_s (every prefix mean counts alike); 'ends' w_1 = "
        "w_Ns = 1/2 (the special and the general action only)",
    )
    fitness_states: Literal["all", "visited"] = choice(
        "all",
        "the states sorted in (4): 'all' = the whole closed subset (N_s = its size, as "
        "written); 'visited' = only states visited by the learning so far",
    )

    def __post_init__(self) -> None:
        if not 0.0 < self.alpha <= 1.0:
            raise ValueError(f"alpha must be in (0, 1], got {self.alpha}")
        if not 0.0 <= self.gamma < 1.0:
            raise ValueError(f"gamma must be in [0, 1), got {self.gamma}")
        if self.temperature <= 0.0:
            raise ValueError(f"temperature must be > 0, got {self.temperature}")
        if not 0.0 < self.p < 1.0:
            raise ValueError(f"p must be in (0, 1), got {self.p}")
        if self.k_f < 0.0:
            raise ValueError(f"k_f must be >= 0 (paper, (6)), got {self.k_f}")
        if self.trials_per_generation < 1 or self.max_steps_per_trial < 1:
            raise ValueError("trials_per_generation and max_steps_per_trial must be >= 1")
        if self.fitness_weights not in ("uniform", "ends"):
            raise ValueError(f"fitness_weights must be 'uniform' or 'ends', got "
                             f"{self.fitness_weights!r}")
        if self.new_action_q not in ("q_init", "state_max"):
            raise ValueError(f"new_action_q must be 'q_init' or 'state_max', got "
                             f"{self.new_action_q!r}")
        if self.new_state_q not in ("q_init", "table_max", "exterior_max"):
            raise ValueError(f"new_state_q must be 'q_init', 'table_max' or 'exterior_max', "
                             f"got {self.new_state_q!r}")
        if self.new_state_q != "q_init" and not self.keep_q:
            raise ValueError(f"new_state_q={self.new_state_q!r} needs keep_q (there is no "
                             f"kept table)")
        if self.fitness_states not in ("all", "visited"):
            raise ValueError(f"fitness_states must be 'all' or 'visited', got "
                             f"{self.fitness_states!r}")


@dataclass(frozen=True)
class MinimalModel:
    """A named reading of the minimal model's open constants, with where it came from."""

    name: str
    source: str
    constants: dict[str, float]  # the task config's fields it sets

    def apply(self, config: Any) -> Any:
        return dataclasses.replace(config, **self.constants)

    def reasons(self, section: str) -> dict[str, str]:
        """``"section.field" -> reason`` of the fields it sets, for ``format_description``."""
        return {f"{section}.{k}": f"{self.name}: {self.source}" for k in self.constants}

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "source": self.source, "constants": self.constants}


def pick_minimal_model(models: dict[str, MinimalModel], name: str, *, backend: str
                       ) -> MinimalModel:
    """The named minimal model; the first of ``models`` is the paper's reading, and any
    other only makes sense on the minimal backend.

    Raises:
        ValueError: an unknown name, or a calibrated model asked of the physics backend.
    """
    if name not in models:
        raise ValueError(f"unknown minimal model {name!r}; known: {', '.join(models)}")
    if name != next(iter(models)) and backend != "minimal":
        raise ValueError("--minimal-model sets the minimal model's constants: it needs "
                         "--backend minimal")
    return models[name]


def parse_override(text: str, preset: Any) -> tuple[str, str, Any]:
    """``section.field=value`` -> ``(section, field, value)``, ``value`` parsed as the type of
    that field of ``preset`` (a task's preset dataclass: its config sections are fields).

    Raises:
        ValueError: no such section or field, or a value of the wrong type.
    """
    name, sep, raw = text.partition("=")
    section, _, field_name = name.partition(".")
    sections = {f.name: getattr(preset, f.name) for f in dataclasses.fields(preset)
                if dataclasses.is_dataclass(getattr(preset, f.name))}
    if not sep or section not in sections or field_name not in {
            f.name for f in dataclasses.fields(sections[section])}:
        raise ValueError(f"expected section.field=value with a field of "
                         f"{', '.join(sections)}, got {text!r}")
    current = getattr(sections[section], field_name)
    kind = type(current)
    annotation = typing.get_type_hints(type(sections[section]))[field_name]
    if current is None:  # an optional setting, None by default: the type it may take
        kinds = [k for k in typing.get_args(annotation) if k is not type(None)]
        kind = kinds[0] if len(kinds) == 1 else kind
    if kind is tuple:
        return section, field_name, _parse_numbers(
            name, raw, current, any_length=Ellipsis in typing.get_args(annotation))
    if kind not in (bool, int, float, str):
        raise ValueError(f"{name} is a {kind.__name__}: --override sets numbers, tuples of "
                         "numbers, flags and names only")
    try:
        if kind is bool:
            if raw.lower() not in ("true", "false"):
                raise ValueError
            value: Any = raw.lower() == "true"
        else:
            value = kind(raw)
            if kind is float and math.isnan(value):
                raise ValueError
    except ValueError:
        raise ValueError(f"{name} takes a {kind.__name__}, got {raw!r}") from None
    return section, field_name, value


def _parse_numbers(name: str, raw: str, current: tuple, *, any_length: bool) -> tuple:
    """``"a,b,c"`` -> a tuple of numbers of ``current``'s elements' type, as many as it holds
    unless the field is ``tuple[T, ...]`` (``any_length``; its config checks the count)."""
    kinds = {type(v) for v in current}
    if not current or not kinds <= {int, float}:
        raise ValueError(f"{name} is not a tuple of numbers: --override cannot set it")
    kind = float if float in kinds else int
    try:
        value = tuple(kind(v) for v in raw.split(","))
    except ValueError:
        value = ()
    count = "" if any_length else f"{len(current)} "
    if (not value or (not any_length and len(value) != len(current))
            or not all(math.isfinite(v) for v in value)):
        raise ValueError(f"{name} takes {count}comma-separated {kind.__name__}s, got {raw!r}")
    return value


def override_preset(preset: Any, overrides: list[tuple[str, str, Any]]) -> Any:
    """``preset`` with each ``(section, field, value)`` changed, named after the changes
    (``selective+ga.elite=20``), every change given its reason; the result is validated by
    the configs' own checks."""
    if not overrides:
        return preset
    changed = {f.name: getattr(preset, f.name) for f in dataclasses.fields(preset)}
    reasons = dict(preset.reasons)
    tags = []
    for section, field_name, value in overrides:
        changed[section] = dataclasses.replace(changed[section], **{field_name: value})
        reasons[f"{section}.{field_name}"] = f"--override of preset {preset.name}"
        shown = ",".join(map(str, value)) if isinstance(value, tuple) else value
        tags.append(f"{section}.{field_name}={shown}")
    changed.update(name="+".join([preset.name, *tags]), reasons=reasons,
                   summary=f"{preset.name} with " + ", ".join(tags))
    return type(preset)(**changed)


def to_dict(config: Any) -> dict[str, Any]:
    """A JSON-ready dict of a (possibly nested) config dataclass."""
    return dataclasses.asdict(config)


def from_record(cls: type, section: dict[str, Any], *, known_only: bool = False) -> Any:
    """The config ``cls`` from its section of a ``config.json`` (``to_dict``'s, with its
    tuples as JSON lists); ``known_only`` drops fields ``cls`` does not have (a run written
    by a later version)."""
    names = {f.name for f in dataclasses.fields(cls)}
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in section.items()
                  if not known_only or k in names})


def describe(config: Any, prefix: str = "") -> list[tuple[str, Any, str, bool]]:
    """Rows (name, value, reason, given_by_paper) of every field, nested configs flattened."""
    rows: list[tuple[str, Any, str, bool]] = []
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        name = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            rows.extend(describe(value, prefix=f"{name}."))
        else:
            rows.append((name, value, f.metadata.get("reason", ""), f.metadata.get("paper", False)))
    return rows


def format_description(config: Any, reasons: dict[str, str] | None = None,
                       section: str = "") -> str:
    """The configuration as aligned text, one field a line, marked paper/open.

    ``reasons`` (``"section.field" -> reason``, a preset's) override the field's own
    reason; a reason starting with ``paper:`` marks a number the paper gives.
    """
    reasons = reasons or {}
    rows = describe(config)
    width = max(len(r[0]) for r in rows)
    lines = []
    for name, value, reason, paper in rows:
        key = f"{section}.{name}" if section else name
        if key in reasons:
            reason = reasons[key]
            paper = reason.startswith("paper:")
        tag = "paper" if paper else "open "
        lines.append(f"  [{tag}] {key:<{width + len(section) + 1}} = {value!r:<10}  {reason}")
    return "\n".join(lines)
