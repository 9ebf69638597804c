"""dynlcd._threads: one thread policy for every computation, entered and left cleanly, from several threads."""

from __future__ import annotations

import threading

import cv2
import numpy as np
import pytest
import torch
from threadpoolctl import threadpool_info

from dynlcd import _threads


def _blas():
    return {d["num_threads"] for d in threadpool_info() if d["user_api"] == "blas"}


def test_policy_fixes_every_library_and_restores_them():
    cv2.setNumThreads(2)
    torch.set_num_threads(2)
    before = _blas()
    with _threads.policy() as p:
        assert p.name == "reproducible"
        assert _blas() == {1} and torch.get_num_threads() == 1 and cv2.getNumThreads() == 1
        with _threads.policy():  # re-entrant
            assert _blas() == {1}
        assert _blas() == {1}
        rec = _threads.describe()
        assert rec["policy"]["blas"] == 1 and rec["torch"] == 1 and rec["opencv"] == 1
        assert {lib["num_threads"] for lib in rec["libraries"] if lib["user_api"] == "blas"} == {1}
    assert _blas() == before and torch.get_num_threads() == 2 and cv2.getNumThreads() == 2


def _one_thread_product():
    from threadpoolctl import threadpool_limits

    rng = np.random.default_rng(0)
    a, b = rng.random((700, 128), dtype=np.float32), rng.random((650, 128), dtype=np.float32)
    with threadpool_limits(1, user_api="blas"):
        ref = a @ b.T
    return a, b, ref


def test_every_thread_computes_with_the_policy_until_the_last_block_closes():
    a, b, ref = _one_thread_product()
    entered, release = threading.Event(), threading.Event()
    seen = {}

    def other():
        with _threads.policy():
            entered.set()
            release.wait(10)
            seen["product"] = a @ b.T  # after the main thread's block closed
            seen["torch"] = torch.get_num_threads()

    t = threading.Thread(target=other)
    t.start()
    entered.wait(10)
    with _threads.policy():
        seen["main"] = a @ b.T
    release.set()
    t.join(10)
    np.testing.assert_array_equal(seen["main"], ref)
    np.testing.assert_array_equal(seen["product"], ref)
    assert seen["torch"] == 1


def test_a_second_policy_is_refused_while_one_is_active():
    other = _threads.ThreadPolicy(name="realtime-test", torch=2)
    with _threads.policy():
        with pytest.raises(RuntimeError, match="one policy at a time"):
            with _threads.policy(other):
                pass
    with _threads.policy(other):  # on its own it applies, and an inner default block keeps it
        with _threads.policy():
            assert _threads.current() == other and torch.get_num_threads() == 2


def test_policy_fields_are_checked_and_named_presets_resolve():
    with pytest.raises(ValueError, match=r"ThreadPolicy.blas: expected an integer >= 1, got 0"):
        _threads.ThreadPolicy(blas=0)
    with pytest.raises(ValueError, match="ThreadPolicy.env"):
        _threads.ThreadPolicy(env=(("A",),))
    with pytest.raises(ValueError, match="unknown thread policy preset 'nope'"):
        _threads.resolve("nope")
    assert _threads.resolve("reproducible") is _threads.DEFAULT_POLICY
    env = _threads.worker_env(_threads.ThreadPolicy(blas=1, openmp=1, env=(("OMP_WAIT_POLICY", "PASSIVE"),)))
    assert env["OPENBLAS_NUM_THREADS"] == env["OMP_NUM_THREADS"] == "1" and env["OMP_WAIT_POLICY"] == "PASSIVE"


def test_float32_products_do_not_depend_on_the_threads_outside_the_policy():
    """Whatever the caller set, a computation under the policy gives the same bits."""
    from threadpoolctl import threadpool_limits

    a, b, ref = _one_thread_product()
    for n in (1, 2):
        with threadpool_limits(n, user_api="blas"):
            with _threads.policy():
                np.testing.assert_array_equal(a @ b.T, ref)


def test_computes_decorator_runs_under_the_policy():
    @_threads.computes
    def f():
        return _blas(), torch.get_num_threads()

    assert f() == ({1}, 1)
