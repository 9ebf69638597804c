"""What pages 21–24 share: the conf of a dynamics page and its synthetic run."""

from __future__ import annotations

from dataclasses import dataclass

from dynlcd._presets import Presets

__all__ = ["DynConf", "dyn_confs", "synthetic_run"]


@dataclass(frozen=True)
class DynConf:
    """Settings of a dynamic-suppression page (21–24).

    Attributes
    ----------
    data_root : str or None
        Real-data folder (ALIKE weights, KITTI); None: :func:`dynlcd.paths.data_root`.
    synth_root : str or None
        A KITTI-layout ``town-loop`` render with labels and dynamic masks
        (``data_synth.generate``; ``dynlcd`` does not import ``data_synth``).
        None skips the synthetic sections.
    extractor : str
        :func:`dynlcd.features.default_extractor` name (``"auto"``: ALIKE-T if
        its weights are found, else ``"builtin"``).
    """

    data_root: str | None = None
    synth_root: str | None = None
    extractor: str = "auto"


dyn_confs = Presets("dynamics experiment", {"smoke": DynConf(extractor="builtin"), "full": DynConf(extractor="auto")})


def synthetic_run(conf: DynConf, extractor, *, progress: bool = False):
    """:func:`dynlcd.dynamics.run_sequence` (default suppressor) on the conf's synthetic sequence.

    Returns
    -------
    dataset : KittiOdometry
    results : list of dynlcd.dynamics.FrameResult
    """
    from dynlcd import dynamics
    from dynlcd.datasets import KittiOdometry

    ds = KittiOdometry(conf.synth_root, "00")
    return ds, dynamics.run_sequence(ds, extractor, "default")
