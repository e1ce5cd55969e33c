"""Provenance: which code made a row, a table, a report (the package's version and git commit)."""

from __future__ import annotations

import functools
import hashlib
import subprocess
from pathlib import Path


def git_commit(path: Path) -> str | None:
    """The commit checked out at ``path`` (a directory in a git checkout) whose files it tracks,
    with ``-dirty-<8 hex>`` appended when tracked files under ``path`` differ from it (``git
    describe --dirty``'s mark, and a digest of the difference, so that two different edits are two
    code versions): rows made by code that no commit holds say so. None outside a checkout, for a
    directory the checkout does not track (a copy installed into an ignored folder), or without git.
    Git is asked not to take its index lock (``--no-optional-locks``), so that a study starting
    does not make the user's own ``git commit`` fail."""

    def git(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            ["git", "--no-optional-locks", *args], cwd=path, capture_output=True, timeout=10, check=False
        )

    try:
        head = git("rev-parse", "HEAD")
        if head.returncode != 0 or not head.stdout.strip() or not git("ls-files", "--", ".").stdout.strip():
            return None
        commit = head.stdout.decode().strip()
        status = git("status", "--porcelain", "--untracked-files=no", "--", ".")
        if status.returncode == 0 and not status.stdout.strip():
            return commit
        diff = git("diff", "HEAD", "--binary", "--", ".")
    except (OSError, subprocess.SubprocessError):
        return None
    return f"{commit}-dirty-{hashlib.sha256(diff.stdout).hexdigest()[:8]}"


def _commit_label(commit: str | None) -> str:
    """A row's ``commit`` for a report: its first 10 digits, and whether the package had changes."""
    if not commit:
        return "no commit"
    if "-dirty" not in commit:
        return commit[:10]
    return f"{commit[:10]} with uncommitted changes to the package ({commit.rpartition('-')[2]})"


@functools.cache
def provenance() -> tuple[str, str | None]:
    """``(package version, git commit)`` of the code this process runs: the commit of the package's
    checkout, marked ``-dirty-<digest>`` when the package's files differ from it
    (:func:`git_commit`); None outside a checkout."""
    from .. import __version__

    return __version__, git_commit(Path(__file__).resolve().parent.parent)


def provenance_text(rows) -> str:
    """One sentence on the code that made ``rows`` (dicts with ``version`` and ``commit``): the
    commit, or that they mix code versions (how many rows each), or uncommitted code."""
    prov = sorted({(r.get("version"), r.get("commit")) for r in rows}, key=str)
    if not prov:
        return ""
    if len(prov) > 1:
        count = {p: sum(1 for r in rows if (r.get("version"), r.get("commit")) == p) for p in prov}
        return (
            "**These rows mix code versions:** "
            + "; ".join(f"{v} at {_commit_label(c)} ({count[(v, c)]} runs)" for v, c in prov)
            + "."
        )
    v, c = prov[0]
    return f"Code: avs-viz {v}" + (f" at commit {_commit_label(c)}." if c else " (not a git checkout).")
