"""Records side by side (shoerig.parallel.map_records): the results and the first error of a one-by-one run."""

import os
import threading
import time

import pytest

from shoerig.errors import ShoerigInputError
from shoerig.parallel import map_records
from shoerig.pipeline import AmbiguousMarkerInput

PARENT = os.getpid()


def _square_or_fail(x):
    if x == 3:
        time.sleep(0.5)   # (so that item 5 fails first in time: the error raised is still item 3's)
    if x in (3, 5):
        raise ShoerigInputError(f"record {x}: unreadable")
    return x * x, os.getpid()


def test_results_in_order_from_other_processes():
    out = map_records(lambda x: (x * x, os.getpid()), list(range(6)), workers=2)
    assert [v for v, _ in out] == [0, 1, 4, 9, 16, 25]
    assert all(pid != PARENT for _, pid in out)  # tracked in forked processes, not here


def test_the_first_error_in_the_records_order_is_raised():
    with pytest.raises(ShoerigInputError, match="record 3: unreadable") as e:
        map_records(_square_or_fail, list(range(6)), workers=2)
    assert any("worker process" in n for n in getattr(e.value, "__notes__", []))   # its traceback kept


def _start_time(x):
    t = time.monotonic()
    time.sleep(0.3)
    return x, t


def test_an_order_hands_the_items_out_first_and_changes_nothing_else():
    # one worker: the loop runs here, in the items' order (the order is only checked)
    out = map_records(_start_time, list(range(3)), workers=1, order=[2, 1, 0])
    assert [v for v, _ in out] == [0, 1, 2]
    out = map_records(_start_time, list(range(4)), workers=2, order=[3, 2, 1, 0])
    assert [v for v, _ in out] == [0, 1, 2, 3]  # results in the items' order
    starts = [t for _, t in out]
    assert max(starts[2:]) < min(starts[:2])    # items 3 and 2 started before 1 and 0 (0.3 s apart)
    # the first error in the items' order, though item 5 was handed out first
    with pytest.raises(ShoerigInputError, match="record 3: unreadable"):
        map_records(_square_or_fail, list(range(6)), workers=2, order=[5, 4, 3, 2, 1, 0])
    with pytest.raises(ValueError, match="each of the 3"):
        map_records(_start_time, list(range(3)), workers=2, order=[0, 0, 1])


def test_an_oserror_of_a_record_is_raised_not_run_again():
    calls = []

    def fn(x):
        if os.getpid() == PARENT:
            calls.append(x)   # (run here: the pool was taken for broken)
        if x == 1:
            raise FileNotFoundError(f"record {x}: no such file")
        return x

    with pytest.raises(FileNotFoundError, match="record 1"):
        map_records(fn, list(range(4)), workers=2)
    assert calls == []


class _Unpicklable(AmbiguousMarkerInput):
    """An error that cannot cross processes: it holds a lock (whatever pickles exceptions, as
    tblib's support does once Dask's tests have loaded it, cannot pickle that)."""

    def __init__(self, message, candidates):
        super().__init__(message, candidates)
        self.lock = threading.Lock()


def test_an_error_that_cannot_cross_processes_is_raised_as_it_is():
    def fn(x):
        if x == 2:
            raise _Unpicklable("record 2: frame 0: two '+' candidates", [(1.0, 2.0), (3.0, 4.0)])
        return x

    with pytest.raises(_Unpicklable) as e:
        map_records(fn, list(range(4)), workers=2)
    assert e.value.candidates == [(1.0, 2.0), (3.0, 4.0)]   # the error itself, raised here


def test_every_result_is_kept_where_such_an_error_does_not_recur():
    def fn(x):
        if x == 2 and os.getpid() != PARENT:   # (only in the worker)
            raise _Unpicklable("record 2: frame 0", [(1.0, 2.0)])
        return x

    assert map_records(fn, list(range(6)), workers=2) == list(range(6))


def test_one_worker_runs_here():
    out = map_records(lambda x: os.getpid(), [0, 1], workers=1)
    assert out == [PARENT] * 2
