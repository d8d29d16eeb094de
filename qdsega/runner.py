"""The generation loop of a run, with its files: config, metrics, checkpoint, records.

A run directory holds (see ``README.md``):

* ``config.json``   every parameter, the package versions, the seed;
* ``metrics.csv``   one row per generation, rewritten atomically each generation;
* ``checkpoint.npz`` written atomically after each generation (no pickle): the next
  population, the random generator's state, the kept Q-table; ``resume`` continues from it
  and ends with exactly the files of an uninterrupted run (``wall_s`` aside);
* ``episodes/genNNN.json`` the greedy behaviour at the recorded generations;
* ``summary.json``  written last: its presence marks a finished run.

A killed run loses at most the generation in progress.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from qdsega.config import GAConfig, QDSEGAConfig
from qdsega.ga import initial_population, reproduce
from qdsega.io import read_csv, read_json, read_npz, write_csv, write_json, write_npz
from qdsega.tasks.base import Task
from qdsega.upper_agent import Memory, learn_generation

CHECKPOINT = "checkpoint.npz"
METRICS = "metrics.csv"
CONFIG = "config.json"
SUMMARY = "summary.json"


class RunDirError(ValueError):
    """The output directory cannot be used as asked (finished, foreign, or not resumable)."""


def config_digest(record: dict[str, Any]) -> str:
    """A stable digest of the run's configuration (package versions excluded)."""
    core = {k: v for k, v in record.items() if k != "versions"}
    return hashlib.sha256(json.dumps(core, sort_keys=True).encode()).hexdigest()[:16]


def check_out_dir(out: Path, record: dict[str, Any], resume: bool) -> None:
    """Refuse a directory that would lose or mix results; never writes.

    Raises:
        RunDirError: ``out`` holds a finished run; holds an unfinished run and ``resume``
            is not set; is a non-empty directory of something else; or holds a run of
            another configuration.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RunDirError(f"--out {out} exists and is not a directory")
    if not out.exists() or not any(out.iterdir()):
        return
    if (out / SUMMARY).exists():
        raise RunDirError(f"--out {out} holds a finished run; choose another directory")
    if not (out / CONFIG).exists():
        raise RunDirError(f"--out {out} is not empty and holds no run")
    if not resume:
        raise RunDirError(f"--out {out} holds an unfinished run; add --resume to continue it")
    if config_digest(read_json(out / CONFIG)) != config_digest(record):
        raise RunDirError(f"--out {out} holds a run of another configuration; cannot resume")


@dataclass
class Run:
    """One run of QDSEGA over a schedule of generations.

    Attributes:
        out: the run directory.
        record: the JSON-ready configuration written to ``config.json``.
        task_for: the task of generation g (1-based); environment changes are new tasks.
        phase_for: the ``phase`` column of generation g (``before`` / ``after``).
        n_generations: total generations.
        qdsega: learning and fitness settings.
        ga: GA settings.
        seed: seeds the run's one random generator.
        record_at: generations whose greedy behaviour is saved under ``episodes/``.
    """

    out: Path
    record: dict[str, Any]
    task_for: Callable[[int], Task]
    phase_for: Callable[[int], str]
    n_generations: int
    qdsega: QDSEGAConfig
    ga: GAConfig
    seed: int
    record_at: set[int] = field(default_factory=set)
    label: str = "run"
    #: called as ``on_record(generation, task, subset, q)`` at the recorded generations
    on_record: Callable[..., None] | None = None

    @classmethod
    def with_change(cls, *, before: Task, after: Task, generations_before: int,
                    n_generations: int, **kwargs: Any) -> Run:
        """A run whose environment (or body) changes once, after ``generations_before``."""
        return cls(task_for=lambda g: before if g <= generations_before else after,
                   phase_for=lambda g: "before" if g <= generations_before else "after",
                   n_generations=n_generations, **kwargs)

    def _save_checkpoint(self, generation: int, population: np.ndarray,
                         rng: np.random.Generator, memory: Memory | None) -> None:
        arrays: dict[str, np.ndarray] = {
            "generation": np.array(generation),
            "population": population,
            "rng_state": np.array(json.dumps(rng.bit_generator.state)),
            "config_digest": np.array(config_digest(self.record)),
        }
        if memory is not None:
            arrays.update(mem_states=memory.states, mem_actions=memory.actions, mem_q=memory.q,
                          mem_visits=memory.visits)
        write_npz(self.out / CHECKPOINT, arrays)

    def _load_checkpoint(self, rng: np.random.Generator) -> tuple[int, np.ndarray, Memory | None]:
        ck = read_npz(self.out / CHECKPOINT)
        if str(ck["config_digest"]) != config_digest(self.record):
            raise RunDirError(f"{self.out / CHECKPOINT} belongs to another configuration")
        rng.bit_generator.state = json.loads(str(ck["rng_state"]))
        memory = None
        if "mem_q" in ck:
            memory = Memory(ck["mem_states"], ck["mem_actions"], ck["mem_q"], ck["mem_visits"])
        return int(ck["generation"]), ck["population"], memory

    def run(self, *, resume: bool = False, stop_after: int | None = None) -> list[dict[str, Any]]:
        """Run (or continue) the schedule; returns the metric rows.

        ``stop_after`` ends the call after that many generations as if the process had been
        killed right after a checkpoint (used by the tests of ``resume``).
        """
        check_out_dir(self.out, self.record, resume)
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / "episodes").mkdir(exist_ok=True)
        rng = np.random.default_rng(self.seed)
        rows: list[dict[str, Any]] = []
        memory: Memory | None = None
        if resume and (self.out / CHECKPOINT).exists():
            done, population, memory = self._load_checkpoint(rng)
            rows = read_csv(self.out / METRICS)[:done]
        else:
            write_json(self.out / CONFIG, self.record)
            done = 0
            population = initial_population(self.ga, self.task_for(1).alphabet_sizes,
                                            self.task_for(1).is_lethal, rng)
        bar = tqdm(total=self.n_generations, initial=done, desc=self.label, unit="gen",
                   disable=not sys.stderr.isatty(), file=sys.stderr)
        for g in range(done + 1, self.n_generations + 1):
            start = time.perf_counter()
            task = self.task_for(g)
            gen = learn_generation(task, population, self.qdsega, rng, memory)
            extras = task.metrics(gen.subset, gen.q, gen.stats, rng)
            if g in self.record_at:
                write_json(self.out / "episodes" / f"gen{g:03d}.json",
                           {"generation": g, "phase": self.phase_for(g),
                            **task.record(gen.subset, gen.q)})
                if self.on_record is not None:
                    self.on_record(g, task, gen.subset, gen.q)
            population = reproduce(population, gen.individual_fitness(self.ga.duplicate_fitness),
                                   self.ga, task.alphabet_sizes, task.is_lethal, rng)
            memory = gen.memory() if self.qdsega.keep_q else None
            rows.append({
                "generation": g, "phase": self.phase_for(g), "gain": gen.stats.gain,
                "n_actions": gen.subset.n_actions, "n_states": gen.subset.n_states,
                "fitness_max": float(gen.fit.max()), "fitness_mean": float(gen.fit.mean()),
                **extras, "wall_s": round(time.perf_counter() - start, 4),
            })
            write_csv(self.out / METRICS, rows)
            self._save_checkpoint(g, population, rng, memory)
            bar.update(1)
            bar.set_postfix(gain=f"{gen.stats.gain:+.2f}", actions=gen.subset.n_actions)
            if stop_after is not None and g >= stop_after and g < self.n_generations:
                bar.close()
                return rows
        bar.close()
        write_json(self.out / SUMMARY, {"generations": self.n_generations, "finished": True})
        return rows
