"""`bnb._threads.single_threaded_blas`: one BLAS thread inside, nested blocks free, limits restored."""

import pytest

threadpoolctl = pytest.importorskip("threadpoolctl")

from bnb import _threads  # noqa: E402


def _blas_threads():
    return [i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]


def _count_sets(monkeypatch):
    """Record every set_num_threads call on bnb's BLAS controllers."""
    calls = []
    for lib in _threads._blas():
        original = lib.set_num_threads
        monkeypatch.setattr(lib, "set_num_threads", lambda n, f=original: calls.append(n) or f(n))
    return calls


def test_nested_blocks_keep_one_thread_and_only_the_outer_restores(monkeypatch):
    if not _blas_threads() or not _threads._blas():
        pytest.skip("no BLAS library found by threadpoolctl")
    with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads()
        calls = _count_sets(monkeypatch)
        with _threads.single_threaded_blas():
            assert set(_blas_threads()) == {1}
            with _threads.single_threaded_blas():
                assert set(_blas_threads()) == {1}
            assert set(_blas_threads()) == {1}  # the inner block did not restore
        assert _blas_threads() == before
        n_libs = sum(b != 1 for b in before)
        # the outer block set each library once and restored it once; the nested one did nothing
        assert calls == [1] * n_libs + [b for b in before if b != 1]


def test_a_library_already_on_one_thread_is_left_alone(monkeypatch):
    if not _threads._blas():
        pytest.skip("no BLAS library found by threadpoolctl")
    with threadpoolctl.threadpool_limits(limits=1, user_api="blas"):
        calls = _count_sets(monkeypatch)
        with _threads.single_threaded_blas():
            assert set(_blas_threads()) == {1}
        assert calls == []
        assert set(_blas_threads()) == {1}


def test_an_exception_inside_restores_the_limit_and_the_depth():
    before = _blas_threads()
    with pytest.raises(RuntimeError), _threads.single_threaded_blas():
        raise RuntimeError("boom")
    assert _blas_threads() == before
    with _threads.single_threaded_blas():
        assert not before or set(_blas_threads()) == {1}
