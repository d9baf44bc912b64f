"""The class a shared explorer serves, as one object every tab reaches (no viser in it): who is
the instructor, the students' names, the last setting sent to the class, the fields locked,
the lessons' answers, the board's rows, the runs shared with the class and the challenge's
ranking. The tabs' own parts (class_tab.py) show it; this holds it, bounded and in memory only.

Every tab joins as a student ("student 1", "student 2", ... in joining order, or the name it
gives, cleaned as a label is). A tab becomes the instructor's by giving the instructor secret
(`claim`): compared in constant time, at most ATTEMPTS_PER_TAB attempts a tab and
ATTEMPTS_PER_SERVER for the whole server within ATTEMPT_WINDOW_S, and never printed. Only the
instructor's tab may send, lock, show runs to the class, set the challenge or read the board;
a student's tab is told what it needs through its `Listener`, called outside the class's lock;
that the board changed, at most every BOARD_EVERY_S, on a thread of the class's own (started
with the first change any tab is to be told of).
"""

from __future__ import annotations

import csv
import hmac
import io
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import flexarm_core as fc

from ..labels import clean_label
from ..runs import result_bytes

MAX_STUDENTS = 60  # tabs on the board at once (present or left and not yet gone)
RUNS_PER_STUDENT = 20  # the last runs of a student the board keeps (for its points and ranks)
LEFT_FOR_S = 300.0  # a student who left stays on the board, greyed out, this long [s]
MAX_SHARED_BYTES = 5_000_000  # a run shared with the class at most (the paper preset's: 0.9 MB)
ATTEMPTS_PER_TAB = 3  # instructor secrets a tab may try within ATTEMPT_WINDOW_S
ATTEMPTS_PER_SERVER = 10  # the same for all the tabs together
ATTEMPT_WINDOW_S = 60.0
BOARD_EVERY_S = 0.5  # a tab is told the board changed at most this often [s]
SEND_GAP_S = 0.5  # settings sent at most this often: each is a load and a run in every tab [s]
Answers = Literal["choice", "shown", "hidden"]  # each student's choice, or the class's


class NotInstructorError(PermissionError):
    """A tab that is not the instructor's asked for what only the instructor may do."""


class TooSoonError(RuntimeError):
    """A setting sent within SEND_GAP_S of the last."""


class Listener(Protocol):
    """What a tab is told of the class (on the thread of whoever caused it)."""

    def sent(self, config: fc.Config, what: str) -> None: ...  # apply it
    def locks(self, paths: frozenset[str]) -> None: ...  # these fields are locked now
    def answers(self, mode: Answers) -> None: ...
    def shown_run(self, label: str, result: fc.SimResult) -> None: ...  # keep it
    def board_changed(self) -> None: ...  # a row, a rank, the challenge or its role changed


MISSED_NEWS = "a tab missed news of the class"  # how the log says one failed (tell_each)


def tell_each(listeners: Iterable[Listener | None], what: Callable[[Listener], None],
              log: Callable[[str], None]) -> None:
    """what(tab) for each tab's listener (None: a tab gone): one tab's failure (a bug, or a
    tab closing meanwhile) is logged and leaves the others theirs."""
    for listener in listeners:
        if listener is None:
            continue
        try:
            what(listener)
        except Exception as exc:
            log(f"flexarm explorer: {MISSED_NEWS}: {type(exc).__name__}: {exc}")


@dataclass(frozen=True)
class RunSummary:
    """What the board holds of one run: its configuration and the metrics it shows."""

    config: fc.Config
    tf_s: float
    settling_time_s: float | None
    peak_torque_nm: tuple[float, float]
    peak_torque_ratio: float
    residual_vibration_energy_j: float

    @classmethod
    def of(cls, result: fc.SimResult) -> RunSummary:
        m = result.metrics
        return cls(result.config, m.tf_s, m.settling_time_s,
                   (float(m.peak_torque_nm[0]), float(m.peak_torque_nm[1])),
                   m.peak_torque_ratio, m.residual_vibration_energy_j)

    @property
    def eta_ddot_max(self) -> tuple[float, float]:
        bound = self.config.maneuver.eta_ddot_max
        return float(bound[0]), float(bound[1])

    @property
    def within_eta_ddot_max(self) -> bool:
        """Both joints' peak torques within the reference's bounds η̈max."""
        return all(p <= b for p, b in zip(self.peak_torque_nm, self.eta_ddot_max, strict=True))


# The challenge's goals: the metric each minimises (None: the run does not count).
GOALS: dict[str, Callable[[RunSummary], float | None]] = {
    "smallest residual vibration": lambda r: r.residual_vibration_energy_j,
    "shortest settling time": lambda r: r.settling_time_s,
    "shortest tf": lambda r: r.tf_s,
    "smallest peak torque ratio": lambda r: r.peak_torque_ratio,
}
CONSTRAINTS: dict[str, Callable[[RunSummary], bool]] = {
    "peak torques within η̈max": lambda r: r.within_eta_ddot_max,
    "settles": lambda r: r.settling_time_s is not None,
}


@dataclass(frozen=True)
class Challenge:
    """The best run of each student by `goal` (a key of GOALS) among those meeting every
    one of `constraints` (keys of CONSTRAINTS)."""

    goal: str
    constraints: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.goal not in GOALS or not set(self.constraints) <= set(CONSTRAINTS):
            raise ValueError(f"unknown challenge: {self.goal!r}, {self.constraints!r}")

    def score(self, run: RunSummary) -> float | None:
        """The run's value of the goal if it meets the constraints, else None."""
        if not all(CONSTRAINTS[c](run) for c in self.constraints):
            return None
        value = GOALS[self.goal](run)
        return value if value is not None and math.isfinite(value) else None

    def text(self) -> str:
        return self.goal + "".join(f", {c}" for c in self.constraints)


@dataclass
class Member:
    """One tab of the class."""

    number: int  # in joining order, from 1
    listener: Listener | None  # None once the tab has left (the class holds nothing of it)
    name: str = ""  # as given (cleaned); "" for "student N"
    left_at: float | None = None
    runs: deque[RunSummary] = field(default_factory=lambda: deque(maxlen=RUNS_PER_STUDENT))
    shared: tuple[str, fc.SimResult] | None = None  # the run shared with the class
    attempts: deque[float] = field(default_factory=deque)  # times of its secrets tried

    @property
    def shown_name(self) -> str:
        return self.name or f"student {self.number}"


@dataclass(frozen=True)
class BoardRow:
    """One student on the board: the last run and what it changes from the class's setting."""

    member: int
    name: str
    present: bool
    changes: tuple[str, ...]  # "path = value" of each value unlike the setting sent
    last: RunSummary | None
    runs: int
    rank: int | None  # in the challenge, from 1


def within_rate(times: deque[float], now: float, limit: int) -> bool:
    """Forget the times older than ATTEMPT_WINDOW_S; whether fewer than `limit` are left."""
    while times and now - times[0] >= ATTEMPT_WINDOW_S:
        times.popleft()
    return len(times) < limit


def shown(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def differences(config: fc.Config, other: fc.Config, paths: Iterable[str]) -> list[str]:
    """"path = value" (config's) for each of the paths where the two configurations differ."""
    return [f"{path} = {shown(fc.get_path(config, path))}" for path in paths
            if fc.get_path(config, path) != fc.get_path(other, path)]


class Classroom:
    """The class of one server. `secret` is the instructor's (None: no tab can become the
    instructor's); `start` the configuration new tabs start from until a setting is sent;
    `paths` the configuration paths the board compares (the tabs' controls); `clock` gives
    seconds (monotonic); `log` gets one line for each tab that becomes the instructor's or is
    refused (never the secret tried)."""

    def __init__(self, secret: str | None, start: fc.Config, paths: Sequence[str],
                 clock: Callable[[], float] = time.monotonic,
                 log: Callable[[str], None] = lambda line: print(line, flush=True)) -> None:
        self.secret = None if secret is None else secret.encode()
        self.start, self.paths, self.clock, self.log = start, tuple(paths), clock, log
        self.lock = threading.Lock()
        self.members: dict[int, Member] = {}
        self.joined = 0  # tabs that have joined so far
        self.instructor: int | None = None
        self.sent: fc.Config | None = None  # the last setting sent to the class
        self.sent_at = -math.inf  # when, by `clock`
        self.locked: frozenset[str] = frozenset()
        self.answer_mode: Answers = "choice"
        self.challenge: Challenge | None = None
        self.attempts: deque[float] = deque()  # every tab's secrets tried
        self.dirty: set[int] = set()  # the members to tell that the board changed
        self.changed = threading.Event()
        self.notifier: threading.Thread | None = None

    # Tabs ---------------------------------------------------------------------------------

    def join(self, listener: Listener) -> int | None:
        """A new tab: its member id, or None if the class is full (MAX_STUDENTS)."""
        with self.lock:
            self._forget_gone()
            if len(self.members) >= MAX_STUDENTS:
                return None
            self.joined += 1
            self.members[self.joined] = Member(self.joined, listener)
            return self.joined

    def leave(self, member: int) -> None:
        """The tab has gone: greyed out on the board, gone after LEFT_FOR_S (at once if it
        made no run); its shared run goes with it."""
        with self.lock:
            m = self.members.get(member)
            if m is None or m.left_at is not None:
                return
            m.left_at, m.listener, m.shared = self.clock(), None, None
            ranked = self.challenge is not None and bool(m.runs)
            if self.instructor == member or not m.runs:
                del self.members[member]
            if self.instructor == member:
                self.instructor = None
        self._board_changed(instructor_only=not ranked)

    def setting(self) -> fc.Config:
        """What the class's tabs start from and are compared with: the last setting sent."""
        return self.sent or self.start

    def locked_for(self, member: int) -> frozenset[str]:
        """The paths this tab may not change (none for the instructor's)."""
        return frozenset() if member == self.instructor else self.locked

    def name_of(self, member: int) -> str:
        with self.lock:
            m = self.members.get(member)
            return "" if m is None else m.shown_name

    def rename(self, member: int, text: str) -> str:
        """The name a tab gives ("Your name"), cleaned as a label; the name it now shows."""
        with self.lock:
            m = self.members[member]
            m.name = clean_label(text)
            name = m.shown_name
        self._board_changed(instructor_only=True)
        return name

    # The instructor -----------------------------------------------------------------------

    def claim(self, member: int, attempt: str) -> tuple[bool, str]:
        """A tab gives the instructor secret: (whether it is the instructor's now, what to
        tell it). Refused without a look at the secret beyond the rate."""
        with self.lock:
            m = self.members.get(member)
            if m is None or self.secret is None:
                return False, "This server has no instructor role."
            now = self.clock()
            if not (within_rate(m.attempts, now, ATTEMPTS_PER_TAB)
                    and within_rate(self.attempts, now, ATTEMPTS_PER_SERVER)):
                self.log(f"flexarm explorer: {m.shown_name}'s tab: instructor secret refused "
                         "(too many tries)")
                return False, (f"Too many tries: a tab may try {ATTEMPTS_PER_TAB} and the "
                               f"class {ATTEMPTS_PER_SERVER} secrets a minute. Wait a minute.")
            m.attempts.append(now)
            self.attempts.append(now)
            right = hmac.compare_digest(attempt.encode(), self.secret)
            if right:
                previous, self.instructor = self.instructor, member
                if previous in self.members and previous != member:
                    self.dirty.add(previous)  # its tab is a student's now: it is told
            self.log(f"flexarm explorer: {m.shown_name}'s tab "
                     + ("is the instructor's" if right else "gave a wrong instructor secret"))
        if not right:
            return False, "That is not the instructor secret."
        self._board_changed(instructor_only=True)
        return True, "This tab is the instructor's: the Class tab runs the class."

    def is_instructor(self, member: int) -> bool:
        return member == self.instructor

    def _check_instructor(self, member: int) -> None:
        if member != self.instructor:
            raise NotInstructorError("only the instructor's tab may do this")

    def send(self, member: int, config: fc.Config, what: str) -> int:
        """The instructor sends a setting (`what` says what it is): every other tab applies
        it, and tabs that join later start from it. How many tabs it went to; TooSoonError
        within SEND_GAP_S of the last."""
        with self.lock:
            self._check_instructor(member)
            now = self.clock()
            if now - self.sent_at < SEND_GAP_S:
                raise TooSoonError(f"the class takes a setting at most every {SEND_GAP_S:g} s")
            self.sent, self.sent_at = config, now
            listeners = self._listeners(but=member)
        tell_each(listeners, lambda tab: tab.sent(config, what), self.log)
        self._board_changed(instructor_only=True)
        return len(listeners)

    def lock_fields(self, member: int, paths: Iterable[str]) -> None:
        """Lock these paths (only these) in every student's tab."""
        with self.lock:
            self._check_instructor(member)
            self.locked = frozenset(paths) & frozenset(self.paths)
            locked, listeners = self.locked, self._listeners(but=member)
        tell_each(listeners, lambda tab: tab.locks(locked), self.log)

    def set_answers(self, member: int, mode: Answers) -> None:
        with self.lock:
            self._check_instructor(member)
            self.answer_mode = mode
            listeners = self._listeners(but=member)
        tell_each(listeners, lambda tab: tab.answers(mode), self.log)

    def set_challenge(self, member: int, challenge: Challenge | None) -> None:
        with self.lock:
            self._check_instructor(member)
            self.challenge = challenge
        self._board_changed()

    # Runs ---------------------------------------------------------------------------------

    def report(self, member: int, result: fc.SimResult) -> None:
        """A tab's run is on its screen: on the board."""
        with self.lock:
            m = self.members.get(member)
            if m is None:
                return
            m.runs.append(RunSummary.of(result))
            ranked = self.challenge is not None
        self._board_changed(instructor_only=not ranked)

    def share(self, member: int, label: str, result: fc.SimResult) -> None:
        """A tab shares a run with the class (its last shared run replaced): the instructor
        may show it in every tab. ValueError for one over MAX_SHARED_BYTES."""
        if result_bytes(result) > MAX_SHARED_BYTES:
            raise ValueError(f"a shared run may take {MAX_SHARED_BYTES / 1e6:g} MB of samples, "
                             f"this one takes {result_bytes(result) / 1e6:.0f} MB")
        with self.lock:
            self.members[member].shared = (clean_label(label), result)
        self._board_changed(instructor_only=True)

    def shared_runs(self, member: int) -> dict[str, int]:
        """The runs shared, each "name: label" -> the member who shared it."""
        with self.lock:
            self._check_instructor(member)
            return {clean_label(f"{m.shown_name}: {m.shared[0]}"): n
                    for n, m in self.members.items() if m.shared is not None}

    def show_shared(self, member: int, student: int) -> str:
        """The instructor shows a student's shared run in every tab, as a kept run named
        "name: label"; the label."""
        with self.lock:
            self._check_instructor(member)
            shared = self.members[student].shared
            if shared is None:
                raise KeyError(student)
            label = clean_label(f"{self.members[student].shown_name}: {shared[0]}")
            listeners = self._listeners()
        tell_each(listeners, lambda tab: tab.shown_run(label, shared[1]), self.log)
        return label

    # The board ----------------------------------------------------------------------------

    def board(self, member: int) -> list[BoardRow]:
        """A row per student (not the instructor), in joining order."""
        with self.lock:
            self._check_instructor(member)
            self._forget_gone()
            setting, ranks = self.setting(), self._ranks()
            return [BoardRow(n, m.shown_name, m.left_at is None,
                             tuple(differences(m.runs[-1].config, setting, self.paths))
                             if m.runs else (), m.runs[-1] if m.runs else None, len(m.runs),
                             ranks.get(n))
                    for n, m in self.members.items() if n != self.instructor]

    def points(self, member: int) -> list[tuple[float, float]]:
        """(tf, residual vibration energy) of every run the board holds, present or not."""
        with self.lock:
            self._check_instructor(member)
            return [(r.tf_s, r.residual_vibration_energy_j) for n, m in self.members.items()
                    if n != self.instructor for r in m.runs]

    def ranking(self) -> list[tuple[int, str, float]]:
        """The challenge's ranking: (member, name, its best score) of each student with a run
        meeting the constraints, best first ([] without a challenge)."""
        with self.lock:
            return self._ranking()

    def rank_of(self, member: int) -> tuple[int | None, int] | None:
        """A tab's rank in the challenge (None if no run of its counts) and how many are
        ranked; None without a challenge."""
        with self.lock:
            if self.challenge is None:
                return None
            ranking = self._ranking()
            return ({n: i for i, (n, _, _) in enumerate(ranking, start=1)}.get(member),
                    len(ranking))

    def board_csv(self, member: int) -> str:
        """The board as CSV, a row per student, for the instructor to download."""
        rows = self.board(member)
        out = io.StringIO()
        writer = csv.writer(out)
        writer.writerow(BOARD_COLUMNS)
        for row in rows:
            r = row.last
            writer.writerow([
                row.name, "yes" if row.present else "no", "; ".join(row.changes),
                *(("",) * 7 if r is None else (
                    f"{r.tf_s:.6g}", "" if r.settling_time_s is None
                    else f"{r.settling_time_s:.6g}", f"{r.peak_torque_nm[0]:.6g}",
                    f"{r.peak_torque_nm[1]:.6g}", f"{r.eta_ddot_max[0]:.6g}",
                    f"{r.eta_ddot_max[1]:.6g}", f"{r.residual_vibration_energy_j:.6g}")),
                row.runs, "" if row.rank is None else row.rank])
        return out.getvalue()

    # Inside the lock ----------------------------------------------------------------------

    def _ranking(self) -> list[tuple[int, str, float]]:
        challenge = self.challenge
        if challenge is None:
            return []
        best = []
        for n, m in self.members.items():
            scores = [s for s in map(challenge.score, m.runs) if s is not None]
            if n != self.instructor and scores:
                best.append((n, m.shown_name, min(scores)))
        return sorted(best, key=lambda entry: (entry[2], entry[0]))

    def _ranks(self) -> dict[int, int]:
        return {n: i for i, (n, _, _) in enumerate(self._ranking(), start=1)}

    def _listeners(self, but: int | None = None) -> list[Listener]:
        return [m.listener for n, m in self.members.items()
                if m.listener is not None and n != but]

    def _forget_gone(self) -> None:
        now = self.clock()
        for n in [n for n, m in self.members.items()
                  if m.left_at is not None and now - m.left_at >= LEFT_FOR_S]:
            del self.members[n]

    def _board_changed(self, instructor_only: bool = False) -> None:
        """Tell the instructor's tab (and the students', for their ranks) the board changed,
        soon: at most every BOARD_EVERY_S, however often it changes."""
        with self.lock:
            present = {n for n, m in self.members.items() if m.listener is not None}
            tell = present & {self.instructor} if instructor_only else present
            if not tell:
                return
            self.dirty |= tell
            if self.notifier is None:
                self.notifier = threading.Thread(target=self._notify, name="class-board",
                                                 daemon=True)
                self.notifier.start()
        self.changed.set()

    def _notify(self) -> None:
        while True:
            self.changed.wait()
            self.changed.clear()
            with self.lock:
                listeners = [self.members[n].listener for n in self.dirty
                             if n in self.members]
                self.dirty = set()
            tell_each(listeners, lambda tab: tab.board_changed(), self.log)
            time.sleep(BOARD_EVERY_S)


BOARD_COLUMNS = ("name", "present", "differs from the setting sent", "tf [s]",
                 "settling time [s]", "peak torque shoulder [N m]", "peak torque elbow [N m]",
                 "eta_ddot_max shoulder [N m]", "eta_ddot_max elbow [N m]",
                 "residual vibration energy [J]", "runs", "rank")
