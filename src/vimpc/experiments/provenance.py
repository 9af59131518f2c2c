"""Which code produced a result: the package version and a hash of its source.

Cached results are reused only when the code that would recompute them is the code
that computed them. A git commit alone misses uncommitted edits and is unknown
outside a checkout, so the key is the installed version plus a digest of every
``.py`` file of the ``vimpc`` package.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import json
import subprocess
from pathlib import Path

#: The ``vimpc`` package directory.
PACKAGE_ROOT = Path(__file__).resolve().parents[1]


def source_hash(root: Path | str = PACKAGE_ROOT) -> str:
    """SHA-256 (first 16 hex digits) of the ``.py`` files under ``root``.

    Each file contributes its path relative to ``root`` and its bytes, in sorted
    order, so renaming, adding or editing a file changes the hash.

    Args:
        root: the package directory.

    Returns:
        16 hex digits.
    """
    root = Path(root)
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()[:16]


def file_digest(path: Path | str) -> str:
    """SHA-256 (first 16 hex digits) of one file's bytes, for a cache manifest."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def distribution_version(name: str) -> str | None:
    """The installed version of the distribution ``name``, or None if it is absent."""
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


def package_version() -> str:
    """The installed version of ``vimpc`` (``"unknown"`` when not installed)."""
    return distribution_version("vimpc") or "unknown"


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """``"<version>+<source hash>"`` of the running ``vimpc`` (computed once)."""
    return f"{package_version()}+{source_hash()}"


def _git_commit(root: Path) -> str | None:
    # The commit of the checkout that holds the package's source (not of the
    # working directory, which may be any other repository or none).
    try:
        out = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    commit = out.stdout.strip()
    return commit if out.returncode == 0 and commit else None


def _installed_commit() -> str | None:
    # pip records the commit of a package installed from a VCS URL (PEP 610).
    try:
        text = importlib.metadata.distribution("vimpc").read_text("direct_url.json")
    except importlib.metadata.PackageNotFoundError:
        return None
    if not text:
        return None
    try:
        commit = json.loads(text).get("vcs_info", {}).get("commit_id")
    except (ValueError, AttributeError):
        return None
    return commit[:7] if isinstance(commit, str) and commit else None


def package_commit(root: Path | str = PACKAGE_ROOT) -> str | None:
    """The short git commit of the running ``vimpc``, or None where it is unknown.

    Read from the git checkout that holds the package's source, else from the
    install record of a package installed from a git URL.

    Args:
        root: the package directory.

    Returns:
        Seven or more hex digits, or None (no checkout, no record, no git).
    """
    return _git_commit(Path(root)) or _installed_commit()


def installed_version() -> str | None:
    """The installed version of ``vimpc``, or None when it is not installed."""
    return distribution_version("vimpc")
