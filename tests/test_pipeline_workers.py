"""Records side by side (pipeline.map_records): the results and the first error of a one-by-one run."""

import os

import pytest

from shoerig.errors import ShoerigInputError
from shoerig.pipeline import AmbiguousMarkerInput, map_records


def _square_or_fail(x):
    if x in (3, 5):
        raise ShoerigInputError(f"record {x}: unreadable")
    return x * x, os.getpid()


def test_results_in_order_from_other_processes():
    out = map_records(lambda x: (x * x, os.getpid()), list(range(6)), workers=2)
    assert [v for v, _ in out] == [0, 1, 4, 9, 16, 25]
    assert all(pid != os.getpid() for _, pid in out)  # tracked in forked processes, not here


def test_the_first_error_in_the_records_order_is_raised():
    with pytest.raises(ShoerigInputError, match="record 3: unreadable"):
        map_records(_square_or_fail, list(range(6)), workers=2)


def test_an_error_that_cannot_cross_processes_is_raised_as_it_is():
    # AmbiguousMarkerInput takes two arguments: unpickled from its args it would be a TypeError
    def fn(x):
        if x == 2:
            raise AmbiguousMarkerInput("record 2: frame 0: two '+' candidates", [(1.0, 2.0), (3.0, 4.0)])
        return x

    with pytest.raises(AmbiguousMarkerInput) as e:
        map_records(fn, list(range(4)), workers=2)
    assert e.value.candidates == [(1.0, 2.0), (3.0, 4.0)]


def test_one_worker_runs_here():
    out = map_records(lambda x: os.getpid(), [0, 1], workers=1)
    assert out == [os.getpid()] * 2
