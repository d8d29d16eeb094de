"""The generation loop of a run, with its files: config, metrics, checkpoint, records.

A run directory holds (see ``README.md``):

* ``config.json``   every parameter, the package versions, the seed;
* ``metrics.csv``   one row per generation, rewritten atomically each generation;
* ``checkpoint.npz`` written atomically after each generation (no pickle): the next
  population, the random generator's state, the kept Q-table; ``resume`` continues from it
  and ends with exactly the files of an uninterrupted run (``wall_s`` aside);
* ``checkpoint-genNNN.npz`` the same, kept after generation NNN (``keep_state_at``: the
  change of an environment-change run, from which a run of another change can start);
* ``episodes/genNNN.json`` the greedy behaviour at the recorded generations, and at any
  other whose metrics ask for it (``RECORD_EPISODE``: e.g. a physics generation whose
  continuous run disagrees with the cache, so that it can be looked at later);
* ``run.lock``      the lock (``fcntl.flock``, exclusive) of the process running in the
  directory, so two processes cannot share a run; it holds that process's id;
* ``summary.json``  written last, after the figures: its presence marks a finished run.

A killed run loses at most the generation in progress; ``resume`` also finishes a run whose
generations are all done but whose figures or summary are not. A directory that cannot be
resumed (a damaged checkpoint, a lost ``metrics.csv``) is refused in one line naming the file,
before anything is written.
"""

from __future__ import annotations

import json
import resource
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from qdsega.adopt import kept_state
from qdsega.config import GAConfig, QDSEGAConfig
from qdsega.ga import initial_population, reproduce
from qdsega.io import CsvRows, read_csv, read_json, read_npz, write_json, write_npz
from qdsega.policy import policy_path, save_policy
from qdsega.rundir import (
    CHECKPOINT,
    CONFIG,
    EPISODES,
    METRICS,
    RECORD_EPISODE,
    SUMMARY,
    RunDirError,
    RunLock,
    check_out_dir,
    config_digest,
    why,
)
from qdsega.tasks.base import Task
from qdsega.upper_agent import Memory, learn_generation, shadow_columns


@dataclass
class _Resumed:
    """What a run continues from: the state after generation ``done``."""

    done: int
    population: np.ndarray
    rng_state: dict[str, Any]
    memory: Memory | None
    rows: list[dict[str, Any]]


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
    #: called as ``on_generation(generation, task, gen)`` (``upper_agent.Generation``) after
    #: each generation's learning; the columns it returns join that generation's row
    #: (diagnostics, e.g. ``experiments.legged_sweep``'s structure ceiling)
    on_generation: Callable[..., dict[str, Any]] | None = None
    #: ``(k, n_genes)`` individuals that take the first ``k`` places of the random initial
    #: population (a diagnosis: do known actions survive?); None = all random
    planted: np.ndarray | None = None
    #: generations whose end state is also kept as ``checkpoint-genNNN.npz`` (the change of
    #: an environment-change run: a run of another change can start there, ``adopt``)
    keep_state_at: set[int] = field(default_factory=set)
    #: the task whose trials shadow generation g's (``learn_generation``'s ``shadow``: e.g.
    #: the minimal backend beside physics), their columns ``shadow_*`` in its row; None: none
    shadow_for: Callable[[int], Task] | None = None
    #: settings (``"section.field"`` of ``record``) that change only how fast the run goes
    #: (threads, say): ``--resume`` continues a run begun under other values of them, whose
    #: ``config.json`` stays the record it began with (``rundir.check_out_dir``)
    speed_only: tuple[str, ...] = ()
    #: settings (``"section.field"``: value) that came after runs were begun, at the value
    #: every run before them had: a ``config.json`` without one resumes where it has that
    #: value (``rundir.same_configuration``)
    added_later: dict[str, Any] = field(default_factory=dict)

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
            "config_digest": np.array(self._begun),
        }
        if memory is not None:
            arrays.update(mem_states=memory.states, mem_actions=memory.actions, mem_q=memory.q,
                          mem_visits=memory.visits)
        if generation in self.keep_state_at:  # first: a run killed between the two writes
            write_npz(self.out / kept_state(generation), arrays)  # redoes the generation
        write_npz(self.out / CHECKPOINT, arrays)

    def adopt(self, source: Path, generation: int,
              also: Callable[[int], list[str]] | None = None) -> None:
        """This new run started from generation ``generation`` of the run in ``source``
        (``qdsega.adopt.adopt``)."""
        from qdsega.adopt import adopt

        adopt(self, source, generation, also)

    def check(self, *, resume: bool) -> None:
        """Everything ``run`` would refuse, refused now, reading only (see ``check_out_dir``;
        with ``resume``, the checkpoint and the files it continues are read and checked)."""
        check_out_dir(self.out, self.record, resume, speed_only=self.speed_only,
                      added=self.added_later)
        if resume and (self.out / CHECKPOINT).exists():
            self._resumed()

    def _begun_as(self) -> str:
        """The digest of the configuration the run began with: its ``config.json``, which
        a resumed run keeps (it may differ from ``record`` in ``speed_only`` settings)."""
        try:
            return config_digest(read_json(self.out / CONFIG))
        except FileNotFoundError:  # not written yet
            return config_digest(self.record)

    def _check_planted(self) -> None:
        """Refuses planted individuals that the first population cannot hold."""
        if self.planted is None:
            return
        sizes = self.task_for(1).alphabet_sizes
        planted = np.asarray(self.planted)
        if (planted.ndim != 2 or planted.shape[1] != len(sizes) or len(planted) == 0
                or len(planted) > self.ga.population_size or planted.min() < 0
                or np.any(planted >= sizes)):
            raise ValueError(f"planted individuals must be (1 to {self.ga.population_size}, "
                             f"{len(sizes)}) genes of the task's alphabets, got shape "
                             f"{planted.shape}")

    def _damaged(self, path: Path, why: str) -> RunDirError:
        return RunDirError(f"{path} {why}; delete {self.out / CHECKPOINT} to rerun the run "
                           "from generation 1 with --resume, or choose a new --out")

    def _resumed(self) -> _Resumed:
        """The state in ``checkpoint.npz`` and the rows before it, each file checked.

        Raises:
            RunDirError: a file is unreadable, of another run, or does not match the others.
        """
        path = self.out / CHECKPOINT
        try:
            ck = read_npz(path)
            digest, done = str(ck["config_digest"]), int(ck["generation"])
            population = ck["population"]
            rng_state = json.loads(str(ck["rng_state"]))
            np.random.default_rng(0).bit_generator.state = rng_state  # refuses a bad one
            memory = None
            if self.qdsega.keep_q:
                memory = Memory(ck["mem_states"], ck["mem_actions"], ck["mem_q"],
                                ck["mem_visits"])
        except Exception as err:  # a damaged zip fails in many ways
            raise self._damaged(path, f"is damaged ({why(err)})") from None
        if digest != self._begun_as():  # config.json's: check_out_dir matched it to ours
            raise self._damaged(path, "belongs to a run of another configuration")
        if not 1 <= done <= self.n_generations:
            raise self._damaged(path, f"is at generation {done}, outside 1..{self.n_generations}")
        sizes = self.task_for(min(done + 1, self.n_generations)).alphabet_sizes
        if (population.dtype.kind not in "iu" or population.shape
                != (self.ga.population_size, len(sizes)) or population.min() < 0
                or np.any(population >= sizes)):
            raise self._damaged(path, "holds a population this run cannot have")
        if memory is not None and (memory.q.ndim != 3 or memory.visits.shape != memory.q.shape[:2]
                                   or memory.q.shape[0] != len(memory.states)
                                   or memory.q.shape[2] != len(memory.actions)):
            raise self._damaged(path, "holds a Q-table whose shapes do not match")
        return _Resumed(done, population, rng_state, memory, self._rows_before(done))

    def _rows_before(self, done: int) -> list[dict[str, Any]]:
        """The metric rows of generations 1..done, and their episodes, checked."""
        path = self.out / METRICS
        try:
            rows = read_csv(path)[:done]
            generations = [int(r["generation"]) for r in rows]
        except FileNotFoundError:
            raise self._damaged(path, f"is missing (the checkpoint is at generation {done})"
                                ) from None
        except Exception as err:
            raise self._damaged(path, f"is damaged ({why(err)})") from None
        if generations != list(range(1, done + 1)):
            raise self._damaged(path, f"holds {len(rows)} of the {done} generations the "
                                "checkpoint has done")
        for g in sorted(g for g in self.record_at if g <= done):
            episode = self.out / EPISODES / f"gen{g:03d}.json"
            try:
                ok = read_json(episode)["generation"] == g
            except FileNotFoundError:
                raise self._damaged(episode, "is missing") from None
            except Exception:
                ok = False
            if not ok:
                raise self._damaged(episode, "is damaged")
        return rows

    def run(self, *, resume: bool = False, stop_after: int | None = None,
            finish: Callable[[], Any] | None = None, quiet: bool = False
            ) -> list[dict[str, Any]]:
        """Run (or continue) the schedule, then ``finish()`` (the figures), then write
        ``summary.json``; returns the metric rows. The directory is locked meanwhile.

        ``stop_after`` ends the call after that many generations as if the process had been
        killed right after a checkpoint (used by the tests of ``resume``). ``quiet``: no
        progress (a bar on a terminal, else one line a generation on stderr).

        Raises:
            RunDirError: as ``check``, or another process holds the directory.
        """
        check_out_dir(self.out, self.record, resume, speed_only=self.speed_only,
                      added=self.added_later)
        self._check_planted()
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise RunDirError(f"--out {self.out}: {err.strerror or why(err)}") from None
        with RunLock(self.out):
            check_out_dir(self.out, self.record, resume, locked=True,  # as it is now, locked
                          speed_only=self.speed_only, added=self.added_later)
            rows, done = self._generations(resume, stop_after, quiet)
            if done < self.n_generations:
                return rows
            if finish is not None:
                finish()
            write_json(self.out / SUMMARY, {
                "generations": self.n_generations, "finished": True,
                "wall_s": round(sum(float(r.get("wall_s", 0.0)) for r in rows), 1),
                # of the process that finished the run (a resumed run: the last one)
                "peak_rss_mb": peak_rss_mb()})
        return rows

    def _generations(self, resume: bool, stop_after: int | None, quiet: bool
                     ) -> tuple[list[dict[str, Any]], int]:
        """The generations still to do; returns the rows and the last generation done."""
        rng = np.random.default_rng(self.seed)
        if resume and (self.out / CHECKPOINT).exists():
            state = self._resumed()
            rng.bit_generator.state = state.rng_state
            done, population, memory, rows = state.done, state.population, state.memory, \
                state.rows
        else:
            write_json(self.out / CONFIG, self.record)
            done, memory, rows = 0, None, []
            population = initial_population(self.ga, self.task_for(1).alphabet_sizes,
                                            self.task_for(1).is_lethal, rng)
            if self.planted is not None:
                population[: len(self.planted)] = self.planted
        self._begun = self._begun_as()  # once: every checkpoint carries it
        (self.out / EPISODES).mkdir(exist_ok=True)
        progress = _Progress(self.label, self.n_generations, done, quiet)
        metrics = CsvRows(self.out / METRICS, rows)
        for g in range(done + 1, self.n_generations + 1):
            row, population, memory = self._generation(g, population, memory, rng)
            rows.append(row)
            metrics.append(row)
            self._save_checkpoint(g, population, rng, memory)
            progress.update(row)
            if stop_after is not None and g >= stop_after and g < self.n_generations:
                progress.close()
                return rows, g
        progress.close()
        return rows, self.n_generations

    def _generation(self, g: int, population: np.ndarray, memory: Memory | None,
                    rng: np.random.Generator) -> tuple[dict[str, Any], np.ndarray, Memory | None]:
        """Learn, measure, record and reproduce generation ``g``."""
        start = time.perf_counter()
        task = self.task_for(g)
        shadow = self.shadow_for(g) if self.shadow_for is not None else None
        gen = learn_generation(task, population, self.qdsega, rng, memory, shadow=shadow)
        extras = task.metrics(gen.subset, gen.q, gen.stats, rng)
        if self.on_generation is not None:
            extras.update(self.on_generation(g, task, gen))
        # a task may ask for this generation's greedy behaviour to be kept (no column)
        also = bool(extras.pop(RECORD_EPISODE, False))
        if g in self.record_at or also:
            write_json(self.out / EPISODES / f"gen{g:03d}.json",
                       {"generation": g, "phase": self.phase_for(g),
                        **task.record(gen.subset, gen.q)})
            save_policy(policy_path(self.out, g), gen.subset, gen.q)
            if self.on_record is not None and g in self.record_at:
                self.on_record(g, task, gen.subset, gen.q)
        if self.ga.evolve:
            population = reproduce(population,
                                   gen.individual_fitness(self.ga.duplicate_fitness), self.ga,
                                   task.alphabet_sizes, task.is_lethal, rng,
                                   elite=gen.elite_individuals(self.ga.elite))
        memory = gen.memory() if self.qdsega.keep_q else None
        row = {
            "generation": g, "phase": self.phase_for(g), "gain": gen.stats.gain,
            "n_actions": gen.subset.n_actions, "n_states": gen.subset.n_states,
            "fitness_max": float(gen.fit.max()), "fitness_mean": float(gen.fit.mean()),
            **extras, **shadow_columns(gen.shadow),
            "wall_s": round(time.perf_counter() - start, 4),
        }
        return row, population, memory


def peak_rss_mb() -> float:
    """This process's peak resident memory [MB] (Linux: ``ru_maxrss`` is in KiB)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return round(peak / (1024 * 1024 if sys.platform == "darwin" else 1024), 1)


class _Progress:
    """A bar on a terminal; one plain line a generation on stderr otherwise (a log file);
    nothing when ``quiet``."""

    def __init__(self, label: str, total: int, done: int, quiet: bool) -> None:
        self.label, self.total = label, total
        self.lines = not quiet and not sys.stderr.isatty()
        self.bar = tqdm(total=total, initial=done, desc=label, unit="gen", file=sys.stderr,
                        disable=quiet or not sys.stderr.isatty())

    def update(self, row: dict[str, Any]) -> None:
        self.bar.update(1)
        self.bar.set_postfix(gain=f"{row['gain']:+.2f}", actions=row["n_actions"])
        if self.lines:
            print(f"{self.label}: generation {row['generation']}/{self.total} ({row['phase']}), "
                  f"gain {row['gain']:+.3f}, actions {row['n_actions']}, "
                  f"{row['wall_s']:.2f} s", file=sys.stderr, flush=True)

    def close(self) -> None:
        self.bar.close()
