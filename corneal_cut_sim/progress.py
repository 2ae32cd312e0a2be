"""Progress on a terminal: tqdm on stderr, disabled when stderr is not a TTY (quiet CI logs)."""
import contextlib
import sys
import threading

#: seconds between redraws of a :func:`stage` spinner
STAGE_REFRESH_S = 0.5


def enabled():
    """True when stderr is a terminal."""
    return sys.stderr.isatty()


def bar(total, desc, unit="it", leave=False, **kwargs):
    """A tqdm bar of `total` steps (None: a counter), silent off a terminal."""
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit=unit, leave=leave, disable=not enabled(),
                dynamic_ncols=True, file=sys.stderr, **kwargs)


def write(text):
    """Print a line to stdout above any bar on screen (flushed, for logs)."""
    from tqdm import tqdm
    tqdm.write(text, file=sys.stdout)
    sys.stdout.flush()


@contextlib.contextmanager
def stage(desc):
    """A spinner with the elapsed time while a step of unknown length runs (the model build and
    numba compilation, a node starting up); left on screen with its duration when done."""
    b = bar(None, desc, leave=True, bar_format="{desc} [{elapsed}]")
    stop = threading.Event()
    ticker = None
    if not b.disable:
        def tick():
            while not stop.wait(STAGE_REFRESH_S):
                b.refresh()
        ticker = threading.Thread(target=tick, name="progress-stage", daemon=True)
        ticker.start()
    try:
        yield b
    finally:
        stop.set()
        if ticker is not None:
            ticker.join()
        b.close()
