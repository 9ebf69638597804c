"""Local-feature extractors behind one protocol (see :mod:`dynlcd.features.base`).

Get an extractor by name::

    from dynlcd.features import get_extractor
    ex = get_extractor("alike-t", weights="path/to/weights/alike")  # or $DYNLCD_ALIKE_WEIGHTS
    ex = get_extractor("builtin")                                    # needs no weights
    ex = get_extractor("surf")                                       # our SURF (seed 004); also "usurf", "surf128", "surf-rtabmap"
    ex = get_extractor("grid", rows=20, cols=20)                     # fixed-partition SURF (seed 004)
    feats = ex.extract(image)              # Features
    desc = ex.describe_at(image, points)   # (P, ex.dim)

``import dynlcd.features`` does not import torch: each extractor's module is
imported when that extractor is asked for.
"""

from __future__ import annotations

import os
from pathlib import Path

from dynlcd.features.base import Extractor, Features, check_image, check_points, to_gray

__all__ = [
    "Extractor",
    "Features",
    "check_image",
    "check_points",
    "to_gray",
    "get_extractor",
    "default_extractor",
    "EXTRACTORS",
    "alike_available",
    "resolve_weights",
    "ALIKE_VARIANTS",
    "ALIKE_WEIGHTS_ENV",
]

#: Environment variable naming an ALIKE weights file or a folder of ``alike-X.pth``.
ALIKE_WEIGHTS_ENV = "DYNLCD_ALIKE_WEIGHTS"

#: The four published ALIKE variants.
ALIKE_VARIANTS = ("alike-t", "alike-s", "alike-n", "alike-l")

#: Names accepted by :func:`get_extractor`.
EXTRACTORS = (*ALIKE_VARIANTS, "builtin", "surf", "usurf", "surf128", "surf-rtabmap", "grid")

#: Factory names of :class:`dynlcd.features.surf.Surf` -> its preset in :data:`dynlcd.features.surf.PRESETS`.
_SURF_EXTRACTORS = {"surf": "surf", "usurf": "usurf", "surf128": "surf128", "surf-rtabmap": "rtabmap"}


def get_extractor(name: str, **kw) -> Extractor:
    """Build a local-feature extractor by name.

    Parameters
    ----------
    name : {"alike-t", "alike-s", "alike-n", "alike-l", "builtin", "surf", "usurf", "surf128", "surf-rtabmap", "grid"}
        ALIKE variants need weights; ``"builtin"`` (corners + gradient
        histograms, :class:`dynlcd.features.builtin.Builtin`) needs none.
        Seed 004 (no weights): ``"surf"``, ``"usurf"`` (upright),
        ``"surf128"`` (extended) and ``"surf-rtabmap"`` (RTAB-Map's threshold
        500, at most 500 features) are :class:`dynlcd.features.surf.Surf`
        presets; ``"grid"`` is :class:`dynlcd.features.grid.GridSurf`
        (fixed partitions).
    **kw
        Passed to the extractor: for ALIKE (:class:`dynlcd.features.alike.Alike`)
        ``weights=`` (a ``.pth`` file or a folder with ``alike-X.pth``; default
        ``$DYNLCD_ALIKE_WEIGHTS``), ``top_k``, ``score_threshold``,
        ``n_limit``, ``radius``, ``subpixel``, ``keep_dense``; for builtin see
        :class:`~dynlcd.features.builtin.BuiltinConfig` fields or ``config=``;
        for the SURF names :class:`~dynlcd.features.surf.SurfConfig` fields
        (overriding the preset); for ``"grid"``
        :class:`~dynlcd.features.grid.GridConfig` fields or ``config=``.

    Returns
    -------
    Extractor
        With ``name``, ``dim``, ``extract(image) -> Features`` and
        ``describe_at(image, points) -> (P, dim)``.

    Raises
    ------
    ValueError
        Unknown name.
    FileNotFoundError
        ALIKE weights not found (nothing is downloaded).
    """
    key = str(name).lower()
    if key.startswith("alike-"):
        from dynlcd.features.alike import ARCHS, Alike

        if key in ARCHS:
            return Alike(key, **kw)
    elif key == "builtin":
        from dynlcd.features.builtin import Builtin

        return Builtin(**kw)
    elif key in _SURF_EXTRACTORS:
        from dynlcd.features.surf import Surf

        return Surf(_SURF_EXTRACTORS[key], **kw)
    elif key == "grid":
        from dynlcd.features.grid import GridSurf

        return GridSurf(**kw)
    raise ValueError(f"name: expected one of {EXTRACTORS}, got {name!r}")


def resolve_weights(variant: str, weights: str | os.PathLike | None = None) -> Path:
    """Find the weights file of an ALIKE ``variant`` (imports no torch).

    Parameters
    ----------
    variant : {"alike-t", "alike-s", "alike-n", "alike-l"}
    weights : path, optional
        A ``.pth`` file, or a folder holding ``<variant>.pth``. Default:
        ``$DYNLCD_ALIKE_WEIGHTS`` (same meaning).

    Raises
    ------
    FileNotFoundError
        When neither is given or the file does not exist.
    """
    if variant not in ALIKE_VARIANTS:
        raise ValueError(f"variant: expected one of {list(ALIKE_VARIANTS)}, got {variant!r}")
    source = "weights"
    if weights is None:
        env = os.environ.get(ALIKE_WEIGHTS_ENV)
        if not env:
            raise FileNotFoundError(
                f"no ALIKE weights for {variant}: pass weights=<file or folder> or set ${ALIKE_WEIGHTS_ENV} "
                f"(nothing is downloaded; use get_extractor('builtin') to run without weights)"
            )
        weights, source = env, f"${ALIKE_WEIGHTS_ENV}"
    p = Path(weights).expanduser()
    if p.is_dir():
        p = p / f"{variant}.pth"
    if not p.is_file():
        raise FileNotFoundError(f"{source}: ALIKE weights file {str(p)!r} not found")
    return p


def alike_available(variant: str = "alike-t", weights=None) -> bool:
    """Whether the weights of ``variant`` can be found (``weights=`` or the env var); imports no torch."""
    try:
        resolve_weights(variant, weights)
    except FileNotFoundError:
        return False
    return True


def default_extractor(name: str = "auto", data_root=None, *, weights=None, **kw) -> Extractor:
    """The book's extractor: ALIKE-T when its weights are found, else the built-in one.

    Parameters
    ----------
    name : str
        ``"auto"`` (ALIKE-T if available, else ``"builtin"``) or any
        :func:`get_extractor` name.
    data_root : path, optional
        Real-data folder (:func:`dynlcd.paths.data_root`); the weights are
        looked for in ``<data_root>/weights/alike``.
    weights : path, optional
        ALIKE weights file or folder (overrides ``data_root``).
    **kw
        Passed to :func:`get_extractor` (e.g. ``keep_dense=True``).

    Returns
    -------
    Extractor
        Its ``name`` says which one it is.
    """
    if weights is None:
        from dynlcd.paths import data_root as find_root

        root = find_root(data_root)
        weights = None if root is None else root / "weights" / "alike"
    if name == "auto":
        name = "alike-t" if alike_available("alike-t", weights) else "builtin"
    if name.startswith("alike"):
        return get_extractor(name, weights=weights, **kw)
    return get_extractor(name, **kw)
