"""The network lab's link changes in flight time: which step each takes effect at.

A lockstep flight takes whatever wall time the machine gives it, so a cut "5 s into the
flight" is a cut at step 5 / dt, never 5 s of wall clock after anything.  The lab has the
plant hold at each step a change is due (plant/step_gate.py), makes the change, waits for
the link emulator to acknowledge it, and releases the plant: the change is in force from
exactly that step's measurements on, whatever the machine's speed.

A cut ``HOST:AT_S:FOR_S`` means, in lockstep and in real time alike:

- the link goes down at step ``round(AT_S / dt)`` (its measurements never reach the host);
- it heals at step ``round((AT_S + FOR_S) / dt)`` (at least one step after the cut), and
  no sooner than ``FOR_S`` of wall clock after the cut took effect: the plant holds at the
  heal step until then.  The flight sees a partition of ``FOR_S`` of flight time, the
  transport one of at least ``FOR_S`` of wall time (its leases and liveliness run on the
  wall clock; in real time the two are the same).
- once healed, the flight goes on when the host is back in it: if the plant had declared
  the host gone, it holds at the heal step until it sees the host again (the transport
  reconnects on its own wall-clock schedule, which a fast lockstep flight would otherwise
  outrun), at most :data:`REJOIN_TIMEOUT_S`.
- ``AT_S`` 0 is the launch, before anything has joined (the flight cannot start without the
  host): the link is down from the start and a heal comes ``FOR_S`` of wall clock after the
  launch.

This module is pure (no processes, no files): :class:`Conductor` is told which holds the
plant has reached and when, and says what to change and which holds to release.
"""

from __future__ import annotations

from dataclasses import dataclass

REJOIN_TIMEOUT_S = 30.0
"""The longest the flight is held at a heal for the healed host to come back (s)."""


@dataclass(frozen=True)
class Change:
    """One scheduled link change: ``host``'s link ``up`` (a heal) or down, at ``step``.

    Attributes
    ----------
    step
        The flight step the change takes effect at (None: at the launch, before step 0).
    host
        The lab host whose link changes.
    up
        True heals the link, False cuts it.
    after_cut_s
        For a heal: the least wall time (s) after its cut took effect; 0 for a cut.
    cut_index
        For a heal: the index in the schedule of the cut it heals; None for a cut.
    """

    step: int | None
    host: str
    up: bool
    after_cut_s: float = 0.0
    cut_index: int | None = None


def schedule(cuts: list[tuple[str, float, float | None]], dt_s: float) -> list[Change]:
    """The changes of ``cuts`` (host, at s, for s or None for good), flight step ``dt_s`` (s).

    Raises
    ------
    ValueError
        A negative time, or a length that is not positive.
    """
    changes: list[Change] = []
    for host, at_s, for_s in cuts:
        if at_s < 0 or (for_s is not None and for_s <= 0):
            raise ValueError(f"{host}:{at_s}:{for_s}: a cut starts at 0 s or later and lasts more than 0 s")
        launch = at_s == 0
        cut_step = None if launch else round(at_s / dt_s)
        changes.append(Change(cut_step, host, False))
        if for_s is not None:
            heal_step = None if launch else max(cut_step + 1, round((at_s + for_s) / dt_s))
            changes.append(Change(heal_step, host, True, for_s, len(changes) - 1))
    return changes


def hold_steps(changes: list[Change], every_step_of: int | None = None) -> list[int]:
    """The steps the plant must hold at: each change's (and every step of a flight of
    ``every_step_of`` steps, when the flight is paced)."""
    steps = {c.step for c in changes if c.step is not None}
    if every_step_of is not None:
        steps |= set(range(every_step_of))
    return sorted(steps)


@dataclass
class Conductor:
    """Which changes are due, and which holds may be released, as the flight goes.

    ``pace_s``: each held step is released no sooner than this long (s) after the plant
    reached it (a test's way of flying a lockstep mission slower than the machine does).
    """

    changes: list[Change]
    holds: list[int]
    pace_s: float = 0.0

    def __post_init__(self) -> None:
        self.done: dict[int, float] = {}
        """Index of each change made -> wall time (s, monotonic) it took effect."""
        self.awaited: dict[str, float] = {}
        """Hosts healed while the plant counted them gone -> when the heal was made (s)."""
        self.rejoin_s: dict[int, float | None] = {}
        """Index of each heal -> how long after it the host was back (s); None: never gone."""
        self._next_hold = 0

    def at_launch(self) -> list[int]:
        """The changes in force from the launch: the cuts at 0 s."""
        return [i for i, c in enumerate(self.changes) if c.step is None and not c.up]

    def next_hold(self) -> int | None:
        """The step the plant will hold at next (None: no more)."""
        return self.holds[self._next_hold] if self._next_hold < len(self.holds) else None

    def due(self, now_s: float, held_step: int | None, held_since_s: float | None) -> list[int]:
        """The changes to make now (indices, in order): the launch heals whose time has
        come, and those of the step the plant is held at (``held_step``, reached at
        ``held_since_s``) whose cut has lasted long enough."""
        out = []
        for i, c in enumerate(self.changes):
            if i in self.done or (c.step is not None and c.step != held_step):
                continue
            if c.step is None and not c.up:
                continue  # a launch cut is made before the start (at_launch)
            if c.up and (c.cut_index not in self.done or now_s - self.done[c.cut_index] < c.after_cut_s):
                continue
            out.append(i)
        return out

    def made(self, index: int, at_s: float, host_gone: bool = False) -> None:
        """Change ``index`` took effect at wall time ``at_s`` (s, monotonic); for a heal,
        ``host_gone``: the plant counts the host gone (the flight then waits for it)."""
        self.done[index] = at_s
        change = self.changes[index]
        if change.up:
            self.rejoin_s[index] = None
            if host_gone:
                self.awaited[change.host] = at_s

    def back(self, host: str, at_s: float) -> None:
        """The plant sees ``host`` again (at wall time ``at_s``, s)."""
        if host in self.awaited:
            healed_at = self.awaited.pop(host)
            for i, c in enumerate(self.changes):
                if c.up and c.host == host and self.done.get(i) == healed_at:
                    self.rejoin_s[i] = at_s - healed_at

    def may_release(self, step: int, now_s: float, held_since_s: float) -> bool:
        """Whether the plant held at ``step`` since ``held_since_s`` may fly on: every
        change of the step made, every host it healed back (or given up on after
        :data:`REJOIN_TIMEOUT_S`) and the pace's time served."""
        pending = any(c.step == step and i not in self.done for i, c in enumerate(self.changes))
        waiting = any(now_s - at < REJOIN_TIMEOUT_S for at in self.awaited.values())
        return not pending and not waiting and now_s - held_since_s >= self.pace_s

    def released(self, step: int) -> None:
        """The hold at ``step`` was released."""
        if self.next_hold() == step:
            self._next_hold += 1
