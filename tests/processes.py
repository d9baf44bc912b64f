"""What the tests read of processes from /proc (Linux): children and CPU time."""

from __future__ import annotations

from pathlib import Path


def children(pid: int) -> list[int]:
    """The process ids of a process's children (every thread's)."""
    return [int(c) for task in Path(f"/proc/{pid}/task").iterdir()
            for c in (task / "children").read_text().split()]


def descendants(pid: int) -> list[int]:
    """The process ids of a process's children, of theirs and so on (local sweep workers are
    children of the server they are forked from, itself a child of the command); none of a
    process that has gone."""
    try:
        found = children(pid)
    except FileNotFoundError:
        return []
    return found + [d for child in found for d in descendants(child)]


def cpu_ticks(pid: int) -> int:
    """User + system CPU time of a process so far [clock ticks]; 0 once it has gone."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except FileNotFoundError:
        return 0
    return int(fields[11]) + int(fields[12])


def running(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"
