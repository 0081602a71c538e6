"""The run's figures drawn in a child process: matplotlib's import and drawing off the
caller's path.

``swarm-bridge sim`` spent about 0.6 s importing matplotlib and 1.3 s drawing its two
PNGs after the simulation, one core idle all the while. :class:`FigureProcess` forks a
child when it is opened, before the simulation, which imports :mod:`swarm_bridge.plots`
(matplotlib) while the caller works; each figure sent to it is then drawn in a process
of its own, forked from that child (matplotlib imported once), while the caller writes
its other outputs. The files are the ones the caller would have written: the same
functions of :mod:`swarm_bridge.plots` draw them from the same arrays (pickled through a
pipe). A figure that fails raises :class:`FigureError` in the caller, with the child's
traceback, at :meth:`FigureProcess.wait`; nothing is swallowed.

The ``fork`` start method (POSIX): the child starts from the caller's imports (numpy,
swarm_bridge) instead of a fresh interpreter. Open it before starting threads.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import traceback
from multiprocessing.connection import Connection
from types import TracebackType
from typing import Any

FIGURES = ("plot_snapshots", "plot_series")
"""The functions of :mod:`swarm_bridge.plots` a figure can name."""


class FigureError(RuntimeError):
    """A figure could not be drawn; the message holds the child's traceback."""


def _draw(name: str, args: tuple[Any, ...], kwargs: dict[str, Any], report: Connection) -> None:
    """Draw one figure (in a grandchild) and report ``None`` or the traceback."""
    try:
        from swarm_bridge import plots

        getattr(plots, name)(*args, **kwargs)
    except BaseException:  # every failure goes back to the caller, none is swallowed
        report.send(traceback.format_exc())
    else:
        report.send(None)
    finally:
        report.close()


def _collect(drawing: list[tuple[str, multiprocessing.Process, Connection]]) -> list[str]:
    """The failures of the figures being drawn, once every one of their processes ended."""
    failures = []
    for name, process, report in drawing:
        try:
            failure = report.recv()
        except EOFError:
            failure = "no report"
        process.join()
        if failure is not None or process.exitcode != 0:
            failures.append(f"{name} (exit code {process.exitcode}): {failure or 'no report'}")
    return failures


def _serve(conn: Connection, other_end: Connection) -> None:
    """The child: import the plots, then draw each figure received in a forked process of
    its own, until ``None``; reply with the list of failures."""
    other_end.close()  # the caller's end: the caller's exit is then an EOF here
    context = multiprocessing.get_context("fork")
    drawing: list[tuple[str, multiprocessing.Process, Connection]] = []
    try:
        from swarm_bridge import plots  # noqa: F401 - the import this process exists for

        while (figure := conn.recv()) is not None:
            name, args, kwargs = figure
            reader, writer = context.Pipe(duplex=False)
            process = context.Process(target=_draw, args=(name, args, kwargs, writer),
                                      name=f"figure {name}")
            process.start()
            writer.close()
            drawing.append((name, process, reader))
    except (EOFError, KeyboardInterrupt):  # the caller went away: finish, report to no one
        _collect(drawing)
        return
    except BaseException:  # the import or a message failed: the caller is told why
        failures = [*_collect(drawing), f"figure process: {traceback.format_exc()}"]
    else:
        failures = _collect(drawing)
    with contextlib.suppress(OSError):  # the caller closed its end: nobody to tell
        conn.send(failures)
    conn.close()


class FigureProcess:
    """A child process drawing figures of :mod:`swarm_bridge.plots` (module doc).

    Use it as a context manager: open before the work whose outputs are drawn,
    :meth:`draw` each figure as soon as its inputs exist, then :meth:`wait` for the
    files. Leaving the block without waiting (an exception) ends the child.
    """

    def __init__(self) -> None:
        context = multiprocessing.get_context("fork")
        self._conn, child_end = context.Pipe()
        self._process = context.Process(target=_serve, args=(child_end, self._conn),
                                        name="figures")
        self._process.start()
        child_end.close()
        self._open = True

    def draw(self, name: str, *args: Any, **kwargs: Any) -> None:
        """Start drawing ``plots.<name>(*args, **kwargs)`` (a name of :data:`FIGURES`)."""
        if name not in FIGURES:
            raise ValueError(f"unknown figure {name!r}; expected one of {FIGURES}")
        if not self._open:
            raise RuntimeError("the figure process has been waited for or closed")
        try:
            self._conn.send((name, args, kwargs))
        except OSError:  # the child ended early: wait() reads why
            self._open = False

    def wait(self) -> None:
        """Block until every figure is written; raise :class:`FigureError` if any failed."""
        if self._open:
            self._open = False
            with contextlib.suppress(OSError):  # the child ended early: its report is
                self._conn.send(None)  # still in the pipe, if it wrote one
        try:
            failures = self._conn.recv()
        except EOFError:
            failures = None
        finally:
            self._conn.close()
            self._process.join()
        if failures is None:
            raise FigureError(f"the figure process ended (exit code {self._process.exitcode}) "
                              "without a report")
        if failures:
            raise FigureError("figures failed:\n" + "\n".join(failures))

    def close(self, timeout: float = 30.0) -> None:
        """End the child without waiting for figures (idempotent): its end of the pipe is
        closed, so that it finishes the figures already started and exits; terminated if
        it has not within ``timeout`` s."""
        self._open = False
        if not self._conn.closed:
            self._conn.close()
        self._process.join(timeout)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join()

    def __enter__(self) -> FigureProcess:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
