"""`bnb._threads.single_threaded_blas`: one BLAS thread inside, nested blocks free, limits restored."""

import pytest

threadpoolctl = pytest.importorskip("threadpoolctl")

from bnb import _threads  # noqa: E402


def _blas_threads():
    return [i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]


def test_nested_blocks_keep_one_thread_and_only_the_outer_restores(monkeypatch):
    before = _blas_threads()
    if not before:
        pytest.skip("no BLAS library found by threadpoolctl")
    ctl = _threads._controller()
    limits = []
    limit = ctl.limit
    monkeypatch.setattr(ctl, "limit", lambda **kw: limits.append(kw) or limit(**kw))
    with _threads.single_threaded_blas():
        assert set(_blas_threads()) == {1}
        with _threads.single_threaded_blas():
            assert set(_blas_threads()) == {1}
        assert set(_blas_threads()) == {1}  # the inner block did not restore
    assert _blas_threads() == before
    assert len(limits) == 1  # the nested block called threadpoolctl not at all


def test_an_exception_inside_restores_the_limit_and_the_depth():
    before = _blas_threads()
    with pytest.raises(RuntimeError), _threads.single_threaded_blas():
        raise RuntimeError("boom")
    assert _blas_threads() == before
    with _threads.single_threaded_blas():
        assert not before or set(_blas_threads()) == {1}
