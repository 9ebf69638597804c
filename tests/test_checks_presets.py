"""dynlcd._checks and dynlcd._presets: messages name the argument, expected and got."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from dynlcd._checks import (
    as_1d,
    as_2d,
    as_array,
    check_choice,
    check_fraction,
    check_int,
    check_positive,
)
from dynlcd._presets import Presets, UnknownPresetError


def test_array_shapes_dtypes_and_values():
    assert as_2d(np.zeros((3, 2)), "D", cols=2).shape == (3, 2)
    assert as_1d([1, 2], "x", n=2, dtype=np.float32).dtype == np.float32
    with pytest.raises(ValueError, match=r"D: expected shape \(N, D\), got \(3,\)"):
        as_2d(np.zeros(3), "D")
    with pytest.raises(ValueError, match=r"D: expected shape \(N, 4\), got \(3, 2\)"):
        as_2d(np.zeros((3, 2)), "D", cols=4)
    with pytest.raises(ValueError, match=r"x: expected shape \(5,\), got \(2,\)"):
        as_1d([1, 2], "x", n=5)
    with pytest.raises(ValueError, match="x: contains NaN or infinite values"):
        as_1d([1.0, np.nan], "x")
    assert np.isnan(as_1d([np.nan], "x", finite=False)).all()
    with pytest.raises(TypeError, match="s: expected a numeric dtype, got <U1"):
        as_array(["a"], "s")
    with pytest.raises(ValueError, match="r: expected an array"):
        as_array([[1, 2], [3]], "r")


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -1.0])
def test_positive_refuses(value):
    with pytest.raises(ValueError, match="radius: expected a finite number"):
        check_positive(value, "radius")


def test_scalars():
    assert check_positive(0, "a", allow_zero=True) == 0.0
    with pytest.raises(ValueError, match="> 0, got 0.0"):
        check_positive(0, "a")
    with pytest.raises(TypeError, match="a: expected a real number, got str"):
        check_positive("3", "a")
    with pytest.raises(TypeError, match="a: expected a real number, got bool"):
        check_positive(True, "a")
    assert check_fraction(1.0, "p") == 1.0
    with pytest.raises(ValueError, match=r"p: expected a number in \[0, 1\), got 1.0"):
        check_fraction(1.0, "p", open_high=True)
    assert check_int(np.int64(3), "k", minimum=1) == 3
    with pytest.raises(ValueError, match=r"k: expected an integer in \[1, inf\], got 0"):
        check_int(0, "k", minimum=1)
    with pytest.raises(TypeError, match="k: expected an integer, got float"):
        check_int(2.0, "k")
    with pytest.raises(ValueError, match=r"mode: expected one of \['a', 'b'\], got 'c'"):
        check_choice("c", "mode", ["a", "b"])


@dataclass(frozen=True)
class Conf:
    k: int = 1


def test_presets_lookup_overrides_and_one_error_type():
    P = Presets("demo", {"small": Conf(1), "big": Conf(8)})
    assert P["big"] == Conf(8) and "small" in P and "nope" not in P and len(P) == 2
    assert P.get_conf("big", k=9) == Conf(9)
    assert P.resolve(Conf(3), k=4) == Conf(4) and P.resolve("small") == Conf(1)
    assert P.get("nope") is None  # still a Mapping
    with pytest.raises(UnknownPresetError, match=r"unknown demo preset 'nope'; expected one of \['big', 'small'\]"):
        P["nope"]
    for err in (ValueError, KeyError):
        with pytest.raises(err):
            P.get_conf("nope")
    with pytest.raises(ValueError, match=r"unknown demo setting\(s\) \['j'\]"):
        P.get_conf("small", j=1)


def test_presets_resolve_refuses_another_type():
    P = Presets("demo", {"small": Conf(1)})
    with pytest.raises(TypeError, match=r"config: expected a Conf or a demo preset name, got dict"):
        P.resolve({"k": 1})


def test_rigid_transforms_and_their_messages():
    from dynlcd._checks import as_transform, check_rigid
    from dynlcd.datasets import DatasetFormatError

    T = check_rigid(np.eye(4)[:3], "pose")
    assert T.shape == (4, 4) and T.dtype == np.float64 and np.array_equal(T, np.eye(4))
    c, s = np.cos(0.3), np.sin(0.3)
    R = np.array([[c, -s, 0, 1.0], [s, c, 0, 2.0], [0, 0, 1, 3.0], [0, 0, 0, 1]])
    assert np.array_equal(check_rigid(R, "pose"), R)
    cases = [(np.eye(3), r"pose: expected shape \(4, 4\) or \(3, 4\), got \(3, 3\)"),
             (np.full((4, 4), np.nan), "pose: contains NaN or infinite values"),
             (np.diag([2.0, 1, 1, 1]), "pose: not a rigid transform: the rotation is not orthonormal"),
             (np.diag([0.0, 0, 0, 1]), "pose: not a rigid transform: the rotation is singular"),
             (np.diag([1.0, 1, -1, 1]), r"pose: not a rigid transform: the rotation is a reflection \(det R = -1\)"),
             (np.vstack([np.eye(4)[:3], [1.0, 0, 0, 1]]), r"pose: last row is \[1.0, 0.0, 0.0, 1.0\]")]
    for bad, match in cases:
        with pytest.raises(ValueError, match=match):
            check_rigid(bad, "pose")
    # a looser tolerance and a file-format error for files, with the same rule
    wobble = np.eye(4)
    wobble[0, 1] = 1e-4
    with pytest.raises(ValueError, match="not orthonormal"):
        check_rigid(wobble, "pose")
    assert check_rigid(wobble, "pose", tol=1e-3)[0, 1] == 1e-4
    with pytest.raises(DatasetFormatError, match="calib.txt line 5"):
        check_rigid(np.diag([1.0, 1, -1, 1]), "calib.txt line 5", error=DatasetFormatError)
    # as_transform: the shape step alone (any finite matrix)
    assert as_transform(np.diag([2.0, 1, 1, 1])[:3], "Tr")[3].tolist() == [0, 0, 0, 1]
    with pytest.raises(ValueError, match="Tr: expected a"):
        as_transform("abc", "Tr")


def test_dtype_kind_messages_say_what_was_expected():
    from dynlcd._checks import as_array

    with pytest.raises(TypeError, match="x: expected a float dtype, got int64"):
        as_array(np.zeros(2, np.int64), "x", kinds="f")
    with pytest.raises(TypeError, match="x: expected a numeric dtype, got <U1"):
        as_array(np.array(["a"]), "x")
