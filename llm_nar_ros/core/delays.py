"""Seeded robot delays and an uneven fleet: when a robot is held back, and how fast each robot goes.

LoRR 2026's ``delayConfig`` in our units: every robot that is not held may start a hold in each interval of
time, with a probability set by ``rate``, lasting a duration drawn uniformly in ``lo..hi``. The same model
serves the offline executors (a time unit is one tick, one move's time: ``integer=True``, whole-tick holds,
``rate`` the probability per tick) and kinematic_sim (seconds of the graph's clock). It knows nothing about
motion: what a held robot does (no progress on its move; braking to rest) is the caller's.

The timeline is a function of the sequence of intervals only: each ``advance`` draws the same numbers for
every robot, in robot order, from one ``numpy`` Generator, held or not, whatever was queried in between.
Two runs with the same seed and the same ticks (lockstep and TPG) see the same random holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Optional, Sequence

import numpy as np

from .errors import ConfigError

EPS = 1e-9  # float sums of dt: a hold that ends within this of an interval's start has ended


@dataclass(frozen=True)
class DelaySpec:
    """Probability per robot per time unit that a hold starts (0: none), and the hold duration range."""

    rate: float = 0.0
    lo: float = 0.0
    hi: float = 0.0

    def __post_init__(self) -> None:
        for part in ("rate", "lo", "hi"):
            value = getattr(self, part)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f"delays: {part} must be a finite number, got {value!r}")
            if value < 0:
                raise ConfigError(f"delays: {part} must be >= 0, got {value!r}")
        if self.rate > 0 and not self.lo > 0:
            raise ConfigError(f"delays: lo must be > 0 when rate > 0 (a hold lasts some time), got {self.lo!r}")
        if self.hi < self.lo:
            raise ConfigError(f"delays: hi must be >= lo ({self.lo!r}), got {self.hi!r}")

    @classmethod
    def parse(cls, text: str) -> "DelaySpec":
        """``"P,LO,HI"`` (``"0.02,2,10"``); ``"0"`` or ``""`` means no delays. Errors name the part at fault."""
        text = (text or "").strip()
        if text in ("", "0"):
            return cls()
        parts = [p.strip() for p in text.split(",")]
        if len(parts) != 3:
            raise ConfigError(f"delays: expected 'P,LO,HI' (rate, shortest and longest hold, e.g. '0.02,2,10') "
                              f"or '0', got {text!r}")
        values = []
        for part, raw in zip(("rate", "lo", "hi"), parts):
            try:
                values.append(float(raw))
            except ValueError:
                raise ConfigError(f"delays: {part} must be a number, got {raw!r} in {text!r}") from None
        return cls(*values)

    @property
    def none(self) -> bool:
        return self.rate == 0


@dataclass(frozen=True)
class Hold:
    """Robot ``robot`` held from model time ``start`` for ``duration`` time units."""

    robot: int
    start: float
    duration: float
    cause: str = "random"  # or "hand": set by ``DelayModel.hold``

    @property
    def end(self) -> float:
        return self.start + self.duration


class DelayModel:
    """Holds of ``robots`` robots drawn from ``spec`` with ``seed``, and their speed factors.

    ``advance(dt)`` is one interval ``[now, now + dt)``: holds that ended by ``now`` are released (listed in
    ``released``), then every robot draws; one that is not held starts a hold with probability
    ``1 - exp(-rate * dt)`` (``integer``: ``1 - (1 - rate) ** dt``, exactly ``rate`` per tick). ``held(i)`` then
    says whether robot i is held during that interval. ``integer=True``: ``dt`` is whole ticks and durations
    are whole ticks, uniform in ``ceil(lo)..floor(hi)``.
    """

    def __init__(self, robots: int, spec: DelaySpec, seed: int, speed: Optional[Sequence[float]] = None,
                 integer: bool = False):
        if isinstance(robots, bool) or not isinstance(robots, int) or robots < 0:
            raise ConfigError(f"delays: robots must be an integer >= 0, got {robots!r}")
        self.robots = robots
        self.integer = bool(integer)
        self.spec = spec
        self.speed = speed
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)
        self.now = 0.0
        self._holds: list[Optional[Hold]] = [None] * robots
        self.released: list[Hold] = []  # the holds the last ``advance`` ended

    @property
    def spec(self) -> DelaySpec:
        return self._spec

    @spec.setter
    def spec(self, spec: DelaySpec) -> None:
        """A new spec applies to holds that start from the next ``advance`` on; running holds keep theirs."""
        if not isinstance(spec, DelaySpec):
            raise ConfigError(f"delays: spec must be a DelaySpec, got {spec!r}")
        if self.integer and spec.rate > 1:
            raise ConfigError(f"delays: rate is a probability per tick offline, must be <= 1, got {spec.rate!r}")
        if self.integer and spec.rate > 0 and math.ceil(spec.lo) > math.floor(spec.hi):
            raise ConfigError(f"delays: lo..hi must hold a whole number of ticks offline, got {spec.lo!r}..{spec.hi!r}")
        self._spec = spec

    @property
    def speed(self) -> tuple[float, ...]:
        return self._speed

    @speed.setter
    def speed(self, speed: Optional[Sequence[float]]) -> None:
        """Per-robot speed factors; ``None`` or empty: every robot 1.0."""
        factors = tuple(float(f) for f in speed) if speed else (1.0,) * self.robots
        if len(factors) != self.robots:
            raise ConfigError(f"delays: speed must have one factor per robot ({self.robots}), got {len(factors)}")
        for i, f in enumerate(factors):
            if not (math.isfinite(f) and f > 0):
                raise ConfigError(f"delays: speed factor of robot {i} must be a finite number > 0, got {f!r}")
        self._speed = factors

    def move_ticks(self, i: int) -> int:
        """Offline: ticks one move of robot i takes, ``ceil(1 / factor)`` (at least 1)."""
        return max(1, math.ceil(1.0 / self._speed[i] - EPS))

    def start_probability(self, dt: float) -> float:
        rate = self._spec.rate
        if self.integer:
            return 1.0 - (1.0 - rate) ** dt
        return -math.expm1(-rate * dt)

    def advance(self, dt: float) -> list[Hold]:
        """One interval of length ``dt``; returns the holds that started in it (robot order)."""
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt >= 0):
            raise ConfigError(f"delays: dt must be a finite number >= 0, got {dt!r}")
        if self.integer and dt != int(dt):
            raise ConfigError(f"delays: dt must be whole ticks offline, got {dt!r}")
        self.released = []
        if dt == 0:
            return []  # no time passed: nothing to draw
        for i, hold in enumerate(self._holds):
            if hold is not None and hold.end <= self.now + EPS:
                self.released.append(hold)
                self._holds[i] = None
        draws = self._rng.random((self.robots, 2))  # every robot, held or not: the stream never depends on state
        p = self.start_probability(dt)
        started = []
        for i in range(self.robots):
            if self._holds[i] is None and draws[i, 0] < p:
                hold = Hold(i, self.now, self._duration(draws[i, 1]))
                self._holds[i] = hold
                started.append(hold)
        self.now += dt
        return started

    def _duration(self, u: float) -> float:
        lo, hi = self._spec.lo, self._spec.hi
        if self.integer:
            first, last = math.ceil(lo), math.floor(hi)
            return float(min(first + int(u * (last - first + 1)), last))
        return lo + u * (hi - lo)

    def held(self, i: int) -> bool:
        """Whether robot i is held: during the last interval, and for now."""
        return self._holds[i] is not None

    def remaining(self, i: int) -> float:
        """Time units of robot i's hold left after ``now`` (0.0 when not held)."""
        hold = self._holds[i]
        return max(0.0, hold.end - self.now) if hold is not None else 0.0

    def current(self, i: int) -> Optional[Hold]:
        return self._holds[i]

    def hold(self, i: int, duration: float) -> Hold:
        """Hold robot i from ``now`` for ``duration`` by hand (tests, an operator). A hold already running that
        ends later is kept; the returned hold is the one asked for."""
        if not 0 <= i < self.robots:
            raise ConfigError(f"delays: robot index must be in 0..{self.robots - 1}, got {i!r}")
        if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not (
                math.isfinite(duration) and duration > 0):
            raise ConfigError(f"delays: hold duration must be a finite number > 0, got {duration!r}")
        hold = Hold(i, self.now, float(duration), cause="hand")
        running = self._holds[i]
        if running is None or running.end < hold.end:
            self._holds[i] = hold
        return hold


class HandHold(NamedTuple):
    robot: int        # index in the fleet's robots
    duration: float


def parse_hand_hold(text: str, robots: Sequence[str]) -> Optional[HandHold]:
    """``"limo3:5.0"``: hold robot limo3 for 5 time units; ``""``: none. ConfigError says what is wrong."""
    text = (text or "").strip()
    if not text:
        return None
    name, sep, seconds = text.rpartition(":")
    if not sep or not name:
        raise ConfigError(f"expected '<robot>:<seconds>' (e.g. '{robots[0] if robots else 'limo1'}:5.0'), "
                          f"got {text!r}")
    if name not in robots:
        shown = ", ".join(list(robots)[:8]) + (", ..." if len(robots) > 8 else "")
        raise ConfigError(f"unknown robot {name!r} (the fleet: {shown})")
    try:
        duration = float(seconds)
    except ValueError:
        duration = float("nan")
    if not (math.isfinite(duration) and duration > 0):
        raise ConfigError(f"the hold of {name} must be a number of seconds > 0, got {seconds!r}")
    return HandHold(list(robots).index(name), duration)
