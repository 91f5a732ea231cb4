"""Independent jobs side by side on forked processes, with the results and the first error of a
one-by-one loop (:func:`map_records`): the records of a campaign, tracked
(:func:`shoerig.pipeline.track_campaign`) or fitted (:func:`shoerig.identify.records.fit_records`)."""

from __future__ import annotations

import itertools
import threading

__all__ = ["map_records"]

_TOKENS = itertools.count()
_JOBS = {}  # token -> (function, items) of each :func:`map_records` running, inherited by its forked processes


def _run_job(token, i):
    fn, items = _JOBS[token]
    try:
        return True, fn(items[i]), None
    except Exception as e:  # returned, not raised: the parent raises the first in the records' order
        import pickle
        import traceback

        tb = traceback.format_exc()
        try:
            pickle.loads(pickle.dumps(e))
            return False, e, tb
        except Exception:
            return False, None, tb  # (an error that cannot cross processes: the parent runs the record again)


#: Set while a :func:`map_records` pool starts (forking while another thread forks or imports could
#: leave the child a lock held for ever): calls from several threads start their pools one at a time
_FORK_LOCK = threading.Lock()


def _stop(ex):
    """Shut a process pool down now: queued jobs cancelled, running ones terminated."""
    ex.shutdown(wait=False, cancel_futures=True)
    for proc in list((getattr(ex, "_processes", None) or {}).values()):
        proc.terminate()


def map_records(fn, items, workers: int = 2, order=None):
    """``[fn(item) for item in items]`` on ``workers`` forked processes; the first error in the
    items' order is raised, as by the loop.

    ``order``: the item indices in the order they are handed to the workers (default: the items'
    own), e.g. the longest first, so that no long job is left to run alone at the end; the
    results and the error raised are the same whatever it is.

    Tracking is Python between compiled kernels (the frame's crop, the candidate's bookkeeping,
    the search when the marker is lost), so threads held each other up on the GIL: a campaign's
    15 records took 9.5 s on two threads and 10.0 s on one. Forked processes inherit ``fn`` and
    its data (a calibration's maps, the markers chosen, a record's arrays) and return only the
    results. The loop
    runs here where processes cannot start (no ``fork``, inside a daemonic pool worker, a broken
    pool). An error that cannot cross processes is raised by running its item again here; an
    interrupt stops the workers.
    """
    import multiprocessing as mp

    if order is not None:
        order = [int(i) for i in order]
        if sorted(order) != list(range(len(items))):
            raise ValueError(f"order must list each of the {len(items)} items' indices once")
    workers = min(max(1, int(workers)), len(items))
    if workers <= 1 or "fork" not in mp.get_all_start_methods() or mp.current_process().daemon:
        return [fn(it) for it in items]
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    token = next(_TOKENS)  # (calls from several threads each have theirs)
    _JOBS[token] = (fn, items)
    out, failed = [], None
    try:
        ex = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork"))
        try:
            with _FORK_LOCK:
                futures = [None] * len(items)
                for i in (range(len(items)) if order is None else order):
                    futures[i] = ex.submit(_run_job, token, i)
            for i, f in enumerate(futures):
                ok, res, tb = f.result()
                if not ok:
                    failed = (i, res, tb)
                    break
                out.append(res)
        except BaseException as e:
            # (an interrupt, or a broken pool: nothing more is waited for)
            _stop(ex)
            if isinstance(e, (BrokenProcessPool, OSError)):
                return [fn(it) for it in items]
            raise
        if failed is None:
            ex.shutdown(wait=True)
        else:
            _stop(ex)   # (the records after a failed one are not waited for)
    finally:
        _JOBS.pop(token, None)
    if failed is None:
        return out
    i, err, tb = failed
    if err is None:
        # the item's own error, raised here; should it not recur, its result is kept
        out.append(fn(items[i]))
        return out + [fn(it) for it in items[i + 1:]]
    err.add_note(f"(raised in a worker process:)\n{tb}")
    raise err
