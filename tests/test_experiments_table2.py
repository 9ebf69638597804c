"""dynlcd.experiments.table2: the baseline rows of one town (MapClosures at the pipeline's and smaller local maps)."""

from __future__ import annotations

import numpy as np

from dynlcd.experiments import table2, table3


class _Town:
    """A dataset stand-in: two laps of the boxes world of tests/test_baselines.py."""

    def __init__(self):
        import sys
        from pathlib import Path

        sys.path.insert(0, str(Path(__file__).parent))
        from test_baselines import _world

        self.scans, self.poses_lidar = _world()
        self.poses = self.poses_lidar

    def __len__(self):
        return len(self.scans)

    def scan(self, i):
        return self.scans[i]


def test_mapclosures_rows_one_per_local_map_extent(monkeypatch):
    town = _Town()
    monkeypatch.setattr(table3, "town_data", lambda conf, seed: (town, None))
    conf = table2.Table2Conf(table3="smoke", baselines=("MapClosures",), k=5, mapclosures_map_ranges=(100.0, 10.0))
    out = table2._baseline_town(conf, table3.confs["smoke"], 0)
    assert list(out) == ["MapClosures", "MapClosures (10 m local maps)"]
    for row in out.values():
        assert len(row["s"]) == len(row["c"]) == len(row["has"]) == len(town)
    # a 160 m loop makes two 100 m maps: too few for the package (it skips a map's 3 predecessors)
    assert not np.isfinite(out["MapClosures"]["s"]).any()
    assert sum(out["MapClosures"]["has"]) > 0  # though there are loops to find
