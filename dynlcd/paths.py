"""Where the real data lives.

Nothing in the project downloads data. Real datasets are read from a folder
the user gives; this module only resolves the default.
"""

from __future__ import annotations

import os
from pathlib import Path

#: Environment variable that overrides the data root.
DATA_ROOT_ENV = "DYNLCD_DATA_ROOT"


def data_root(path: str | os.PathLike | None = None, *, required: bool = False) -> Path | None:
    """Resolve the root folder of the real data.

    Parameters
    ----------
    path : str or path-like, optional
        An explicit folder. When given it must exist.
    required : bool
        Raise instead of returning None when no folder is found.

    Returns
    -------
    pathlib.Path or None
        ``path`` if given; else ``$DYNLCD_DATA_ROOT`` if set; else the first
        ``shared/data`` folder found in the current directory or one of its
        parents; else None.
    """
    if path is not None:
        p = Path(path).expanduser()
        if not p.is_dir():
            raise FileNotFoundError(f"data root {str(p)!r} is not a directory")
        return p.resolve()
    env = os.environ.get(DATA_ROOT_ENV)
    if env:
        p = Path(env).expanduser()
        if not p.is_dir():
            raise FileNotFoundError(f"${DATA_ROOT_ENV}={env!r} is not a directory")
        return p.resolve()
    here = Path.cwd().resolve()
    for parent in (here, *here.parents):
        candidate = parent / "shared" / "data"
        if candidate.is_dir():
            return candidate
    if required:
        raise FileNotFoundError(
            f"no real data found: pass a path, set ${DATA_ROOT_ENV}, "
            "or place it in a shared/data folder here or in a parent folder"
        )
    return None
