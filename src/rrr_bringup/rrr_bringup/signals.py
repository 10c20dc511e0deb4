"""SIGINT / SIGTERM of the command-line tools (rrr-trial, rrr-demo): SIGTERM (``timeout``,
CI, ``docker stop``) is raised in the main thread like Ctrl-C, and :class:`signals_held`
defers both over a section that must not be cut (closing a bag), so every exit path
closes the bag and writes the summary."""
from __future__ import annotations

import signal
import threading


class Interrupted(KeyboardInterrupt):
    """SIGTERM (``timeout``, CI, ``docker stop``), raised in the main thread like Ctrl-C's
    KeyboardInterrupt so every exit path closes the bag and writes the summary."""

    def __init__(self, signum: int = signal.SIGTERM):
        self.signum = signum
        super().__init__(signal.Signals(signum).name)


def _on_sigterm(signum, _frame):
    raise Interrupted(signum)


def install_signal_handlers() -> None:
    """SIGTERM -> :class:`Interrupted` in the main thread (SIGINT stays KeyboardInterrupt).
    Call before rclpy.init in a command's main()."""
    signal.signal(signal.SIGTERM, _on_sigterm)


def signal_name(ex: KeyboardInterrupt) -> str:
    """The signal a KeyboardInterrupt stands for: Ctrl-C's carries no name (SIGINT),
    :class:`Interrupted` carries its own (SIGTERM)."""
    return str(ex) if isinstance(ex, Interrupted) else "SIGINT"


def exit_code_of(ex: KeyboardInterrupt) -> int:
    """128 + the signal number, as a shell reports a process that a signal ended."""
    return 128 + (ex.signum if isinstance(ex, Interrupted) else signal.SIGINT)


class signals_held:
    """Context manager: SIGINT / SIGTERM that arrive inside are held and raised (as
    KeyboardInterrupt / Interrupted) when it exits. Main thread only (elsewhere: no-op);
    nested ones hold until the outermost exits. Entering the same one again while it is
    active is a no-op (a hold begun inside a callee, ended by its caller's ``with``)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)
    _held = False  # a signals_held is active: one nested inside it is a no-op (the outer
    #               holds what arrives until the whole block is done)

    def __init__(self):
        self.got: list[int] = []
        self.saved = None

    def __enter__(self):
        if self.saved is not None:   # this one holds already
            return self
        self.got = []
        if threading.current_thread() is threading.main_thread() and not signals_held._held:
            signals_held._held = True
            self.saved = {s: signal.getsignal(s) for s in self.SIGNALS}
            for s in self.SIGNALS:
                signal.signal(s, lambda signum, _f: self.got.append(signum))
        return self

    def __exit__(self, *exc):
        if self.saved is not None:
            for s, h in self.saved.items():
                signal.signal(s, h)
            signals_held._held = False
        saved, self.saved = self.saved, None
        if self.got and exc[0] is None:
            sig = self.got[0]
            if sig == signal.SIGINT:
                raise KeyboardInterrupt
            if saved.get(sig) not in (signal.SIG_IGN, None):
                raise Interrupted(sig)
        return False
