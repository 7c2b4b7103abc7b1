"""A study's specification: the scenario, the fixed ``--set`` values, the grid axes, the
random draws, the runs per grid point and the seed; and, from it, every run's scenario.

Run ``i`` is grid point ``i // n``, repetition ``i % n``. Its random draws come from
``numpy.random.SeedSequence([seed, i])``, so a run's values depend on the study and its
index only, never on the chunk or the worker that computes it. Each run's scenario is
the raw TOML with the ``--set`` values, then the run's values, validated exactly like
``quadadrc simulate --set`` (:func:`quadadrc.scenario.validate_scenario`).
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from quadadrc.scenario import (ScenarioError, _read_toml, apply_overrides, is_flight, parse_overrides,
                               validate_scenario)

__all__ = ["Axis", "Draw", "StudySpec", "parse_grid", "parse_random", "DISTRIBUTIONS", "run_seed",
           "SEED_FIELDS", "value_kind"]

#: Random distributions of ``--random KEY=DIST(...)``: name → number of arguments.
#: normal(mu, sigma); uniform(a, b) on [a, b); loguniform(a, b), 0 < a < b (log-uniform);
#: choice(v1, v2, ...) one of the values, equally likely.
DISTRIBUTIONS = {"normal": 2, "uniform": 2, "loguniform": 2, "choice": None}
#: Seeds of a flight scenario a study gives each run (unless fixed by --set or an axis).
SEED_FIELDS = ("sensing.mocap.seed", "sensing.link.seed", "wind.seed")
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_DIST = re.compile(r"^\s*(?P<name>[a-z]+)\s*\((?P<args>[^()]*)\)\s*$")


def _key(item: str, option: str) -> tuple[str, str]:
    key, sep, raw = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError([f"{option} {item!r}: expected KEY=..., a dotted scenario key"], "study")
    parse_overrides([f"{key}=0"])  # the key's syntax, checked like --set
    return key, raw.strip()


def _number(text: str, what: str) -> float | int:
    text = text.strip()
    if not re.fullmatch(_NUMBER, text):
        raise ScenarioError([f"{what}: {text!r} is not a number"], "study")
    value = float(text)
    if not math.isfinite(value):
        raise ScenarioError([f"{what}: {text!r} is not finite"], "study")
    return int(text) if re.fullmatch(r"[-+]?\d+", text) else value


def _word(text: str, what: str) -> float | int | bool | str:
    """A listed value: a number, ``true``/``false``, or a word (a string field's value,
    e.g. ``rk4``; quotes optional)."""
    text = text.strip()
    if re.fullmatch(_NUMBER, text):
        return _number(text, what)
    if text in ("true", "false"):
        return text == "true"
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        text = text[1:-1]
    if not text or not re.fullmatch(r"[A-Za-z0-9_.+\-]+", text):
        raise ScenarioError([f"{what}: {text!r} is neither a number nor a word (letters, digits, _ . + -)"],
                            "study")
    return text


def value_kind(values: Sequence[Any], what: str = "values") -> str:
    """``"number"``, ``"bool"`` or ``"string"``: the one type of a grid axis's or a
    choice's values (the column type of the dataset).

    Raises
    ------
    ScenarioError
        The values mix types (``1,rk4``).
    """
    kinds = {"bool" if isinstance(v, bool) else "string" if isinstance(v, str) else "number" for v in values}
    if len(kinds) > 1:
        raise ScenarioError([f"{what}: the values mix {' and '.join(sorted(kinds))}s; give one kind"], "study")
    return kinds.pop() if kinds else "number"


@dataclass(frozen=True)
class Axis:
    """A grid axis: ``key`` takes each of ``values`` (``--grid KEY=START:STOP:N`` or
    ``KEY=v1,v2``; listed values may be words, a categorical axis: ``KEY=rk4,sampled``)."""

    key: str
    values: tuple

    @property
    def kind(self) -> str:
        """``number``, ``bool`` or ``string``."""
        return value_kind(self.values, f"--grid {self.key}")

    def as_dict(self) -> dict:
        return {"key": self.key, "values": list(self.values)}


@dataclass(frozen=True)
class Draw:
    """A random value per run: ``key`` ~ ``dist(*args)``."""

    key: str
    dist: str
    args: tuple

    @property
    def kind(self) -> str:
        """``number``, or for ``choice`` of words / booleans ``string`` / ``bool``."""
        return value_kind(self.args, f"--random {self.key}") if self.dist == "choice" else "number"

    def sample(self, rng: np.random.Generator) -> Any:
        a = self.args
        if self.dist == "normal":
            return float(rng.normal(a[0], a[1]))
        if self.dist == "uniform":
            return float(rng.uniform(a[0], a[1]))
        if self.dist == "loguniform":
            return float(math.exp(rng.uniform(math.log(a[0]), math.log(a[1]))))
        return a[int(rng.integers(len(a)))]

    def as_dict(self) -> dict:
        return {"key": self.key, "dist": self.dist, "args": list(self.args)}


def parse_grid(item: str) -> Axis:
    """``KEY=START:STOP:N`` (N evenly spaced values, ends included, to 12 significant
    digits; integers stay integers when every value is whole and START and STOP are
    written as integers) or ``KEY=v1,v2,...`` (numbers, ``true``/``false``, or words for
    a string field: ``outer_loop.observer_method=rk4,sampled``; one kind per axis)."""
    key, raw = _key(item, "--grid")
    what = f"--grid {key}"
    if ":" in raw:
        parts = raw.split(":")
        if len(parts) != 3:
            raise ScenarioError([f"{what}={raw}: expected START:STOP:N"], "study")
        start, stop = _number(parts[0], what), _number(parts[1], what)
        n = _number(parts[2], what)
        if not isinstance(n, int) or n < 1:
            raise ScenarioError([f"{what}={raw}: N must be a whole number >= 1"], "study")
        vals = np.linspace(float(start), float(stop), n) if n > 1 else np.array([float(start)])
        if isinstance(start, int) and isinstance(stop, int) and all(float(v).is_integer() for v in vals):
            values = tuple(int(v) for v in vals)
        else:
            values = tuple(float(f"{v:.12g}") for v in vals)  # 0.8, not linspace's 0.7999999999999999
    else:
        values = tuple(_word(v, what) for v in raw.split(","))
        value_kind(values, f"{what}={raw}")
    if len(set(values)) != len(values):
        raise ScenarioError([f"{what}={raw}: values repeat"], "study")
    return Axis(key, values)


def parse_random(item: str) -> Draw:
    """``KEY=normal(mu, sigma)``, ``uniform(a, b)``, ``loguniform(a, b)`` or ``choice(v1, ...)``."""
    key, raw = _key(item, "--random")
    what = f"--random {key}"
    m = _DIST.match(raw)
    if not m or m["name"] not in DISTRIBUTIONS:
        raise ScenarioError([f"{what}={raw}: expected one of {', '.join(f'{d}(...)' for d in DISTRIBUTIONS)}"],
                            "study")
    name = m["name"]
    conv = _word if name == "choice" else _number
    args = tuple(conv(a, what) for a in m["args"].split(",")) if m["args"].strip() else ()
    if name == "choice":
        value_kind(args, f"{what}={raw}")
    need = DISTRIBUTIONS[name]
    if need is not None and len(args) != need:
        raise ScenarioError([f"{what}={raw}: {name} takes {need} arguments"], "study")
    if name == "choice" and not args:
        raise ScenarioError([f"{what}={raw}: choice needs at least one value"], "study")
    if name == "normal" and not args[1] >= 0:
        raise ScenarioError([f"{what}={raw}: sigma must be >= 0"], "study")
    if name in ("uniform", "loguniform") and not args[0] < args[1]:
        raise ScenarioError([f"{what}={raw}: needs a < b"], "study")
    if name == "loguniform" and not args[0] > 0:
        raise ScenarioError([f"{what}={raw}: needs 0 < a"], "study")
    return Draw(key, name, tuple(float(a) if name != "choice" else a for a in args))


def run_seed(study_seed: int, run: int) -> np.random.SeedSequence:
    """The seed sequence of run ``run`` of a study seeded ``study_seed``."""
    return np.random.SeedSequence([int(study_seed), int(run)])


@dataclass
class StudySpec:
    """Everything that defines a study's results (hashed into its manifest).

    Parameters
    ----------
    scenario : dict
        The raw scenario (TOML after ``extends``), ``name`` set.
    source : str
        Where it was read (for messages).
    fixed : list of str
        ``--set KEY=VALUE`` items, applied to every run.
    axes, draws : lists of :class:`Axis` and :class:`Draw`
    n : int
        Runs per grid point.
    seed : int
        The study seed.
    controller : str
        The paper model's controller (flight scenarios run the outer ADRC loop).
    chunk : int
        Runs per task (one core call for the paper model).
    indices : list of str
        Indices computed from each run's logged signals (:mod:`quadadrc.study.indices`),
        columns beside the core summary; empty: no log is kept.
    """

    scenario: dict
    source: str
    fixed: list = field(default_factory=list)
    axes: list = field(default_factory=list)
    draws: list = field(default_factory=list)
    n: int = 1
    seed: int = 0
    controller: str = "adrc"
    chunk: int = 256
    indices: list = field(default_factory=list)

    @classmethod
    def from_file(cls, path: str | Path, **kw: Any) -> "StudySpec":
        """Read the scenario file (``name`` defaults to its stem) and build the spec."""
        path = Path(path)
        data = _read_toml(path)
        data.setdefault("name", path.stem)
        return cls(scenario=data, source=str(path), **kw)

    # ------------------------------------------------------------------ identity
    def as_dict(self) -> dict:
        return {"scenario": self.scenario, "fixed": list(self.fixed), "axes": [a.as_dict() for a in self.axes],
                "draws": [d.as_dict() for d in self.draws], "n": self.n, "seed": self.seed,
                "controller": self.controller, "chunk": self.chunk,
                **({"indices": list(self.indices)} if self.indices else {})}  # old studies keep their digest

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: str = "manifest") -> "StudySpec":
        return cls(scenario=d["scenario"], source=source, fixed=list(d["fixed"]),
                   axes=[Axis(a["key"], tuple(a["values"])) for a in d["axes"]],
                   draws=[Draw(x["key"], x["dist"], tuple(x["args"])) for x in d["draws"]],
                   n=int(d["n"]), seed=int(d["seed"]), controller=d["controller"], chunk=int(d["chunk"]),
                   indices=list(d.get("indices", [])))

    def digest(self) -> str:
        """SHA-256 of the canonical JSON of :meth:`as_dict` (a study's identity)."""
        text = json.dumps(self.as_dict(), sort_keys=True, separators=(",", ":"), default=str)
        return hashlib.sha256(text.encode()).hexdigest()

    # ------------------------------------------------------------------ runs
    @property
    def keys(self) -> list[str]:
        """The varied keys: grid axes, then random draws."""
        return [a.key for a in self.axes] + [d.key for d in self.draws]

    @property
    def points(self) -> int:
        return math.prod(len(a.values) for a in self.axes)

    @property
    def runs(self) -> int:
        return self.points * self.n

    @property
    def chunks(self) -> int:
        return -(-self.runs // self.chunk)

    def chunk_runs(self, index: int) -> range:
        return range(index * self.chunk, min((index + 1) * self.chunk, self.runs))

    def flight(self) -> bool:
        return is_flight(self.base())

    def _grid_values(self, point: int) -> list:
        out = []
        for axis in reversed(self.axes):  # the last axis varies fastest
            point, j = divmod(point, len(axis.values))
            out.append(axis.values[j])
        return out[::-1]

    def run_values(self, run: int) -> tuple[dict, int]:
        """The varied values of run ``run`` (key → value) and its 63-bit seed."""
        point = run // self.n
        values = dict(zip((a.key for a in self.axes), self._grid_values(point)))
        ss = run_seed(self.seed, run)
        rng = np.random.default_rng(ss)
        for d in self.draws:
            values[d.key] = d.sample(rng)
        return values, int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))

    def base(self):
        """The scenario with the ``--set`` values only, validated."""
        data = apply_overrides(copy.deepcopy(self.scenario), parse_overrides(self.fixed))
        return validate_scenario(data, self.source)

    def scenario_for(self, values: Mapping[str, Any], seed: int | None = None):
        """The validated scenario of one run (``--set`` values, then ``values``); a flight
        scenario's seeds (:data:`SEED_FIELDS`) come from ``seed`` unless fixed."""
        data = apply_overrides(copy.deepcopy(self.scenario), parse_overrides(self.fixed))
        items = [(k.split("."), v) for k, v in values.items()]
        fixed = {f.partition("=")[0].strip() for f in self.fixed} | set(values)
        if seed is not None and _is_rigid(data):
            items = [(k.split("."), (seed + i) % 2**31) for i, k in enumerate(SEED_FIELDS) if k not in fixed] + items
        data = apply_overrides(data, items)
        return validate_scenario(data, self.source)

    def check(self) -> None:
        """Validate, before anything runs or is written: the base scenario, then the first
        and last grid point with their first draws (a bad key or value names itself)."""
        from quadadrc.scenario import check_with_core

        from quadadrc.study.indices import check_indices

        base = self.base()
        check_indices(self.indices, base)
        for run in sorted({0, self.runs - 1}):
            values, seed = self.run_values(run)
            scn = self.scenario_for(values, seed)
            if is_flight(scn):
                check_with_core(scn, source=self.source)
            else:
                if getattr(scn.controller, self.controller, None) is None:
                    raise ScenarioError([f"--controller {self.controller}: no [controller.{self.controller}] "
                                         f"section; defined: {', '.join(scn.defined_controllers())}"], self.source)
                check_with_core(scn, [self.controller], source=self.source)


def _is_rigid(data: Mapping[str, Any]) -> bool:
    plant = data.get("plant")
    return isinstance(plant, Mapping) and plant.get("model") == "rigid"


def grid_product(axes: Sequence[Axis]) -> list[tuple]:
    """Every grid point, the last axis fastest (the run order)."""
    return list(itertools.product(*(a.values for a in axes)))
