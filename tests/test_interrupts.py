"""An interrupt always stops a command (warp_rbc.interrupts): Python drops the exception of a
signal that arrives while a destructor runs (Warp frees its arrays in ``__del__``), so the
command line's handlers note the signal and the run raises it again at its next safe point."""

import gc
import signal
import sys

import pytest

from warp_rbc.interrupts import Terminated, deferred_signals, handling_interrupts, raise_pending


class SignalsInDestructor:
    """An object whose destructor receives ``signum`` (as a Warp array's may, by chance)."""

    def __init__(self, signum):
        self.signum = signum

    def __del__(self):
        signal.raise_signal(self.signum)


@pytest.fixture(autouse=True)
def python_sigint_handler():
    """Python's own SIGINT handler while a test runs (a shell starts background jobs with SIGINT
    ignored, and Python then keeps it ignored)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


@pytest.fixture
def dropped(monkeypatch) -> list:
    """The exceptions Python drops ("Exception ignored in ..."), by type."""
    seen = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: seen.append(u.exc_type))
    return seen


def test_python_drops_an_interrupt_raised_in_a_destructor(dropped):
    # the cause, under Python's own SIGINT handler: the exception is dropped and the code goes on
    SignalsInDestructor(signal.SIGINT)
    gc.collect()
    assert dropped == [KeyboardInterrupt]


@pytest.mark.parametrize("signum, exc", [(signal.SIGINT, KeyboardInterrupt), (signal.SIGTERM, Terminated)])
def test_a_dropped_signal_is_raised_at_the_next_safe_point(signum, exc, dropped):
    with handling_interrupts():
        SignalsInDestructor(signum)
        gc.collect()
        assert dropped == [exc]  # dropped where it arrived
        with pytest.raises(exc):
            raise_pending()
    raise_pending()  # handled: nothing pending once the command is done


def test_a_signal_raised_where_it_arrives_and_held_in_a_deferred_block():
    with handling_interrupts():
        with pytest.raises(KeyboardInterrupt):
            with deferred_signals():
                signal.raise_signal(signal.SIGINT)
                done = True  # the block ran to its end before the interrupt
        assert done
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the old handler is back
