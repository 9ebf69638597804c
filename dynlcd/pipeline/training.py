"""NetVLAD training for the pipeline on other sequences than the test ones."""

from __future__ import annotations

import numpy as np

from dynlcd.pipeline.detector import LoopPipeline

__all__ = ["train_netvlad"]


def train_netvlad(pipe: LoopPipeline, sequences, *, variant: str | None = None, triplet=None,
                  seed: int | None = None, progress: bool | None = None):
    """NetVLAD for one suppression variant, trained on other sequences than the test ones.

    The paper trains on KITTI sequences and tests on others. Here: k-means
    centres on up to ``pipe.config.vocab_frames`` frames pooled evenly from
    all training sequences, then triplet fine-tuning
    (:func:`dynlcd.netvlad.train_triplet`) on every training frame, with this
    variant's soft weights applied as at test time. Sequences are kept apart:
    a positive is always a revisit within the same sequence.

    Parameters
    ----------
    pipe : LoopPipeline
        Its config gives K, the weighting reading and the suppressor;
        ``pipe.netvlad`` is not changed.
    sequences : list of (SequenceFeatures, ndarray (F, 4, 4))
        Per training sequence: its features (:meth:`~dynlcd.pipeline.detector.LoopPipeline.extract`)
        and LiDAR → world poses.
    variant : str, optional
        Suppression variant (default ``pipe.config.variant``).
    triplet : dynlcd.netvlad.TripletConfig, optional
    seed : int, optional
        k-means and training seed (default ``pipe.config.seed``).
    progress : bool, optional
        tqdm bar over the epochs (default ``pipe.progress``).

    Returns
    -------
    layer : dynlcd.netvlad.NetVLADLayer
    history : list of float
        Mean triplet loss per epoch.
    """
    from dynlcd.netvlad import TripletConfig, train_triplet

    if not sequences:
        raise ValueError("sequences: need at least one training sequence")
    cfg = pipe.config
    seed = cfg.seed if seed is None else int(seed)
    triplet = TripletConfig() if triplet is None else triplet
    feats, weights, positions = [], [], []
    offset = 0.0
    for k, (f, poses) in enumerate(sequences):
        poses = np.asarray(poses, float)
        if poses.shape != (len(f), 4, 4):
            raise ValueError(f"sequences[{k}]: poses expected shape ({len(f)}, 4, 4), got {poses.shape}")
        feats += list(f)
        weights += pipe.suppress(list(f), poses, variant)
        xyz = poses[:, :3, 3].copy()
        xyz[:, 0] += offset - xyz[:, 0].min()
        offset = xyz[:, 0].max() + 10.0 * triplet.neg_radius + 1.0  # no cross-sequence positives
        positions.append(xyz)
    layer = pipe.kmeans_layer(feats, seed)
    history = train_triplet(layer, [x.desc for x in feats], np.concatenate(positions), weights=weights,
                            config=triplet, seed=seed, progress=pipe.progress if progress is None else progress)
    return layer, history
