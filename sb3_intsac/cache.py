"""The per-user cache folder of the project (downloaded data, benchmark checkpoints)."""

import os
import sys
from pathlib import Path


def user_cache_dir(*parts: str) -> Path:
    """
    ``<the platform's user cache>/sb3_intsac/<parts...>``.

    The platform's user cache is ``$XDG_CACHE_HOME`` (else ``~/.cache``) on Linux, ``~/Library/Caches`` on macOS
    and ``%LOCALAPPDATA%`` on Windows. Nothing is created.

    :param parts: sub-folders
    :return: the path
    """
    if sys.platform.startswith("win"):
        base = Path(os.environ.get("LOCALAPPDATA", Path.home() / "AppData" / "Local"))
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Caches"
    else:
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base.joinpath("sb3_intsac", *parts)
