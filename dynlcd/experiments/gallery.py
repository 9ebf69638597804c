"""A failure gallery of one ``dynlcd run`` on a KITTI-layout sequence (the gallery's worked example).

``main(conf, root=...)`` runs ``dynlcd run`` (the command, in-process) on the
sequence unless a complete run folder for the same conf and data is already
cached, then (``write=True``) writes its gallery
(:func:`dynlcd.viz.gallery.write_gallery`); a notebook passes the run folder
to :func:`dynlcd.viz.gallery.show` instead, which writes and displays it.
The notebooks give ``root`` from ``data_synth`` (a short synthetic town
loop); a user gives any KITTI-odometry folder.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from dynlcd import cache
from dynlcd._presets import Presets
from dynlcd.experiments._base import kitti_inputs, resolve_conf

__all__ = ["GalleryConf", "confs", "main"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GalleryConf:
    """Settings of the gallery example.

    Attributes
    ----------
    name : str
    sequence : str
    config : str
        Pipeline preset of ``dynlcd run``.
    frames : str or None
        ``START:STOP`` of ``dynlcd run --frames`` (None: all).
    radius : float
        Loop radius (m).
    min_gap : int
        Minimum frame gap of a loop.
    n_false, n_miss : int
        Cases shown.
    dpi : int
    threads : int
    """

    name: str = "full"
    sequence: str = "00"
    config: str = "fast"
    frames: str | None = None
    radius: float = 4.0
    min_gap: int = 50
    n_false: int = 8
    n_miss: int = 8
    dpi: int = 70
    threads: int = 1


confs: Presets[GalleryConf] = Presets("gallery experiment", {
    "full": GalleryConf(),
    "smoke": GalleryConf(name="smoke", n_false=4, n_miss=4, dpi=50),
})


def main(conf: GalleryConf | str = "full", *, root, cache_dir=None, progress: bool = False, write: bool = True,
         **overrides) -> dict:
    """Run (or reuse) ``dynlcd run`` on ``root`` and write the run's gallery.

    Parameters
    ----------
    conf : GalleryConf or str
    root : path
        KITTI-odometry-layout folder (``sequences/``, ``poses/``).
    cache_dir : path, optional
        The run folder goes to ``<cache>/gallery/<key>/run`` (see :func:`dynlcd.experiments.cache_root`).
    progress : bool
        Progress bars of the run.
    write : bool
        Write the gallery (else only make sure the run folder exists).

    Returns
    -------
    dict
        ``run_dir``, ``page`` (the gallery's ``index.html``, None without ``write``) and ``metrics``
        (``metrics.json``).
    """
    import json

    from dynlcd.cli import main as cli
    from dynlcd.pipeline import RunFolderError, read_run

    conf = resolve_conf(conf, confs, **overrides)
    root = Path(root).expanduser()
    if not root.is_dir():
        raise FileNotFoundError(f"root: {root} is not a folder (expected a KITTI-odometry layout)")
    run_dir = cache.entry_dir(cache.key("gallery", conf, inputs=kitti_inputs(root, conf.sequence, under=".")),
                              cache_dir) / "run"
    try:
        read_run(run_dir, config=conf.config)
        fresh = False
        log.info("gallery: reusing %s", run_dir)
    except RunFolderError:
        fresh = True
    if fresh:
        run_dir.parent.mkdir(parents=True, exist_ok=True)
        argv = ["run", "--dataset", "kitti", "--root", str(root), "--sequence", conf.sequence, "--config", conf.config,
                "--out", str(run_dir), "--radius", str(conf.radius), "--min-gap", str(conf.min_gap),
                "--threads", str(conf.threads)]
        if conf.frames:
            argv += ["--frames", conf.frames]
        if not progress:
            argv.append("--no-progress")
        if cli(argv) != 0:
            raise RuntimeError(f"dynlcd {' '.join(argv)} failed (see the message above)")
    from dynlcd.viz.gallery import write_gallery

    page = write_gallery(run_dir, n_false=conf.n_false, n_miss=conf.n_miss, dpi=conf.dpi) if write else None
    return dict(run_dir=run_dir, page=page, metrics=json.loads((run_dir / "metrics.json").read_text()))
