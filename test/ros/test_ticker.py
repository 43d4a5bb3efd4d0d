"""The free-running step's schedule (`ckcm_ros.ros.node.Ticker`), on a clock the test gives it."""

from ckcm_ros.ros.node import Ticker

PERIOD = 1_000_000  # ns


def _ticker(catch_up: int) -> tuple[Ticker, list[int]]:
    ran: list[int] = []
    ticker = Ticker(PERIOD * 1e-9, lambda: ran.append(1), catch_up)
    ticker.next_ns = 0  # the first tick is due at t = 0
    return ticker, ran


def _turns(ticker: Ticker, now: int, turns: int) -> None:
    for _ in range(turns):
        ticker.run_if_due(now)


def test_a_stall_within_catch_up_runs_the_missed_ticks_back_to_back():
    ticker, ran = _ticker(catch_up=3)
    _turns(ticker, int(3.5 * PERIOD), turns=10)  # ticks 0, 1, 2, 3 are due at 3.5 periods
    assert len(ran) == 4
    assert ticker.next_ns == 4 * PERIOD  # the schedule kept
    assert (ticker.skipped, ticker.caught_up) == (0, 3)  # ticks 0, 1, 2 ran a period or more late


def test_a_stall_beyond_catch_up_resumes_from_now_and_counts_the_skipped_ticks():
    ticker, ran = _ticker(catch_up=3)
    _turns(ticker, int(5.5 * PERIOD), turns=10)
    assert len(ran) == 1
    assert ticker.next_ns == 6 * PERIOD  # the next period boundary after now
    assert (ticker.skipped, ticker.caught_up) == (5, 0)


def test_without_catch_up_a_whole_period_late_is_skipped():
    ticker, ran = _ticker(catch_up=0)
    _turns(ticker, int(0.9 * PERIOD), turns=3)  # less than a period late: on schedule
    assert len(ran) == 1 and ticker.next_ns == PERIOD
    _turns(ticker, int(2.5 * PERIOD), turns=3)
    assert len(ran) == 2 and ticker.next_ns == 3 * PERIOD
    assert (ticker.skipped, ticker.caught_up) == (1, 0)


def test_no_tick_before_it_is_due():
    ticker, ran = _ticker(catch_up=3)
    _turns(ticker, -1, turns=3)
    assert ran == [] and ticker.due_in(-PERIOD) == PERIOD * 1e-9
