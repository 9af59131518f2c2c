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


def package_version() -> str:
    """The installed version of ``vimpc`` (``"unknown"`` when not installed)."""
    try:
        return importlib.metadata.version("vimpc")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """``"<version>+<source hash>"`` of the running ``vimpc`` (computed once)."""
    return f"{package_version()}+{source_hash()}"
