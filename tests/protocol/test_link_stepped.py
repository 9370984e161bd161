"""McuLink against the simulator's McuCore stepped by hand on a real pty: lines can be lost and
statuses sent at chosen moments, which a free-running SimProcess cannot arrange."""

from __future__ import annotations

import os
import time
import tty

import pytest

from firmware_protocol import codec as c
from firmware_protocol.errors import McuError
from firmware_protocol.link import McuLink
from firmware_protocol.sim.core import McuCore, SimConfig

from .test_link_pty import five_curve_job


class SteppedMcu:
    """McuCore on the master side of a pty; ``lose(line)`` True drops a host line before the MCU decodes it."""

    def __init__(self, lose=lambda line: False):
        self.master, self.slave = os.openpty()
        for fd in (self.master, self.slave):
            tty.setraw(fd)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.executed: list[dict] = []
        self.core = McuCore(SimConfig(boot_id="C0FFEE01", time_scale=50), time.monotonic(),
                            exec_log=self.executed.append)
        self.lines = c.LineSplitter()
        self.lose = lose

    def step(self, read: bool = True) -> None:
        now = time.monotonic()
        if read:
            try:
                data = os.read(self.master, 65536)
            except BlockingIOError:
                data = b""
            self.core.on_lines([line for line in self.lines.feed(data) if not self.lose(line)], now)
        self.core.tick(now)
        self.send(self.core.take_output(), now)

    def send(self, frames: list[bytes], now: float) -> None:
        for frame in frames:
            os.write(self.master, frame)

    def close(self) -> None:
        os.close(self.master)
        os.close(self.slave)


class StopLoss:
    """A ``lose`` for SteppedMcu: drops the next ``left`` host lines that carry a STOP."""

    def __init__(self, left: int):
        self.left = left

    def __call__(self, line: bytes) -> bool:
        if b"STOP" in line and self.left > 0:
            self.left -= 1
            return True
        return False


def pump(link, mcu, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        mcu.step()
        link.poll(0.003)


def pump_until(link, mcu, done, timeout_s):
    """Step both ends until ``done()`` or ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and not done():
        mcu.step()
        link.poll(0.003)


def cleared_link(mcu):
    """A link through its handshake and the operator's reset: the MCU idle, ready for a job."""
    link = McuLink(mcu.path)
    link.connect()
    pump(link, mcu, 0.3)
    link.begin_clear()
    pump(link, mcu, 0.3)
    return link


@pytest.fixture
def stepped():
    made = []

    def make(**kw):
        made.append(SteppedMcu(**kw))
        return made[-1]

    yield make
    for m in made:
        m.close()


def test_a_lost_stop_is_repeated_though_a_status_from_before_it_says_idle(stepped):
    lost = StopLoss(0)
    mcu = stepped(lose=lost)
    link = cleared_link(mcu)
    assert link.status.state == "idle"
    link.start_job(five_curve_job(points=10))
    while link._job is None or link._job.sent == 0:
        mcu.step()
        link.poll(0.003)
    mcu.step(read=False)                  # the job's frames wait in the pty, unread
    mcu.core._status(time.monotonic())    # a routine status, idle, already on the wire
    mcu.step(read=False)
    lost.left = 3                         # all three copies of the STOP are lost on the line
    link.stop()
    link.poll(0.02)                       # the host reads the idle status sent before the STOP
    pump(link, mcu, 2.0)
    assert mcu.core.state == "stopped" and link.counters["stops_sent"] >= 2
    assert len(mcu.executed) <= 2, mcu.executed   # before: six segments cut after stop(), then running on
    link.close()


def test_an_info_with_no_counts_per_rev_is_an_axis_mismatch_not_a_crash(stepped):
    mcu = stepped()
    link = McuLink(mcu.path)
    link.connect()
    link.poll(0.01)
    sent = os.read(mcu.master, 4096)
    nonce = int(sent.split(b"HELLO 1 ")[1].split(b"*")[0])
    info = c.Info(1, nonce, 32, 1000, 100, "C0FFEE01", 250000, 10000, 0, 0, 600000, 10000, 2000, 0, 300000,
                  5000, 2000, -24000, 200000)
    os.write(mcu.master, c.encode(2, info))
    with pytest.raises(McuError) as e:
        for _ in range(20):
            link.poll(0.01)
    assert e.value.code == "axis_mismatch" and "x_counts_per_rev" in e.value.message
    link.close()


def fill_the_line(fd):
    for _ in range(100):  # the kernel moves bytes on between its buffers late (a loaded machine):
        taken = 0         # fill until a pause frees nothing more, or the link's frames would fit for minutes
        try:
            while True:
                taken += os.write(fd, b"x" * 1024)
        except BlockingIOError:
            pass
        if taken == 0:
            break
        time.sleep(0.05)


def test_a_stop_on_a_line_that_stopped_draining_goes_out_at_once(stepped):
    """STOP drops what the OS still holds for the line to find room for itself; it never waits on it."""
    mcu = stepped()
    link = McuLink(mcu.path)
    link.connect()
    pump(link, mcu, 0.3)
    fd = os.open(mcu.path, os.O_WRONLY | os.O_NONBLOCK | os.O_NOCTTY)
    fill_the_line(fd)
    stops = link.counters["stops_sent"]
    t = time.monotonic()
    link.stop()
    assert time.monotonic() - t < 0.05
    assert link.counters["stops_sent"] == stops + 1  # written, not only logged as not sent
    os.close(fd)
    link.close()


def test_a_line_that_stops_draining_never_stalls_poll_and_is_lost(stepped):
    mcu = stepped()
    link = McuLink(mcu.path)
    link.connect()
    pump(link, mcu, 0.3)
    assert link.handshake_done
    # the MCU stops reading (hung firmware, a stuck adapter): the line's buffer fills
    fd = os.open(mcu.path, os.O_WRONLY | os.O_NONBLOCK | os.O_NOCTTY)

    fill_the_line(fd)
    longest, lost = 0.0, None
    end = time.monotonic() + 3.0
    while time.monotonic() < end and lost is None:
        mcu.step(read=False)                        # it still talks: its statuses arrive
        t = time.monotonic()
        try:
            link.poll(0)
        except McuError as e:
            lost = e
        longest = max(longest, time.monotonic() - t)
        time.sleep(0.01)
    os.close(fd)
    assert lost is not None and lost.code == "link_lost", lost
    assert longest < 0.05, longest                 # before: 0.5 s on every poll, waiting on the write
    t = time.monotonic()
    link.stop()                                     # the port is down now: stop() neither waits nor raises
    assert time.monotonic() - t < 0.05
    link.close()


def test_a_status_older_than_the_acks_says_nothing_of_the_job(stepped):
    """The status announcing the job lost on the line: the last one the host holds predates the job, while
    the ACKs of its segments arrive; only a status that itself counts our segments may judge the job lost."""
    mcu = stepped()
    link = cleared_link(mcu)
    assert link.status.state == "idle" and link.status.job_id == 0
    job = five_curve_job(points=10)
    link.start_job(job)
    held_back = []
    real_take = mcu.core.take_output

    def without_statuses():  # every STA lost on the line, the ACKs delivered
        out = real_take()
        held_back.extend(f for f in out if b" STA " in f)
        return [f for f in out if b" STA " not in f]

    mcu.core.take_output = without_statuses
    pump_until(link, mcu, lambda: link.status.segments_acked >= 3, 5)
    st = link.status
    assert st.segments_acked >= 3 and st.job_id != job.job_id  # the held status predates the job
    assert st.segments_acked_in_status == 0
    mcu.core.take_output = real_take
    pump_until(link, mcu, lambda: link.status.job_id == job.job_id, 5)
    st = link.status
    assert held_back and st.job_id == job.job_id and st.segments_acked_in_status > 0
    link.close()


def test_a_round_trip_longer_than_the_hello_repeat_still_completes_the_handshake(stepped):
    """Every INFO comes back 150 ms after its HELLO: at a fixed 80 ms repeat each one answers an older HELLO
    and is not taken, so the handshake never completes (handshake_failed on a loaded host)."""
    mcu = stepped()
    delay_s, queued = 0.15, []
    real_take = mcu.core.take_output

    def late():
        now = time.monotonic()
        queued.extend((now + delay_s, f) for f in real_take())
        due = [f for t, f in queued if t <= now]
        queued[:] = [(t, f) for t, f in queued if t > now]
        return due

    mcu.core.take_output = late
    link = McuLink(mcu.path, open_timeout_s=3.0)
    link.connect()
    pump_until(link, mcu, lambda: link.info is not None, 3.5)
    assert link.info is not None and not link._errors, link._errors
    link.close()


def running_link(mcu, points=10):
    link = cleared_link(mcu)
    link.start_job(five_curve_job(points=points))
    return link


def test_a_stop_from_another_thread_is_repeated_whatever_status_the_poller_reads_meanwhile(stepped):
    """stop() is the one method safe from another thread. A status read by the polling thread while that
    STOP is being written answers an older Q: it must not end the repeats (before, the repeats were armed
    before the STOP's token was taken, so an idle status from before it ended them and a lost STOP stayed lost)."""
    mcu = stepped(lose=lambda line: b"STOP" in line)  # every copy of every STOP lost
    link = running_link(mcu)
    pump_until(link, mcu, lambda: link._job is not None and link._job.sent > 0, 2.0)
    old = c.Status("idle", "C0FFEE01", 0, None, None, 0, 0, 0, False, None, 1, 32, 0, False, link._stop_token)
    real = link.port.send_stop

    def send_stop(flush):  # the polling thread's turn, in the middle of the STOP's write
        link._on_status(old)
        return real(flush)

    link.port.send_stop = send_stop
    link.stop()
    assert link._stop_pending
    link.port.send_stop = real
    stops = link.counters["stops_sent"]
    pump(link, mcu, 1.0)
    assert link.counters["stops_sent"] > stops  # repeated, as PROTOCOL.md §8 has it
    link.close()


def test_a_fault_and_a_reboot_read_in_one_pass_are_both_raised(stepped):
    """Before: poll raised the first error of a pass and dropped the rest, so the reboot went unreported."""
    mcu = stepped()
    link = running_link(mcu)
    pump(link, mcu, 0.3)
    core = mcu.core
    core._latch(time.monotonic(), "stall")          # STA fault stall, then the board resets: BOOT, STA fault reset
    core.reboots += 1
    core._boot(time.monotonic())
    os.write(mcu.master, b"".join(core.take_output()))
    raised = []
    end = time.monotonic() + 1.5
    while time.monotonic() < end:
        mcu.step()
        try:
            link.poll(0.01)
        except McuError as e:
            raised.append(e.code)
    assert raised == ["mcu_fault_stall", "mcu_reset"]
    link.close()


def test_a_link_timeout_mid_job_repeats_its_stop(stepped):
    """The MCU's transmitter dies mid-job and the first STOPs are lost: the link stops hearing it, and its STOP
    must be repeated like stop()'s (before: sent once; the heartbeats kept the MCU's watchdog fed and the
    queue ran out with the saw on)."""
    lost = StopLoss(3)
    mcu = stepped(lose=lost)
    link = running_link(mcu, points=40)
    pump_until(link, mcu, lambda: mcu.executed, 3.0)
    mcu.core.mute_until = float("inf")               # its transmitter dead: nothing more reaches the host
    err = None
    end = time.monotonic() + 3.0
    while err is None and time.monotonic() < end:
        mcu.step()
        try:
            link.poll(0.003)
        except McuError as e:
            err = e
    assert err is not None and err.code == "link_timeout"
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        mcu.step()
        try:
            link.poll(0.003)
        except McuError:
            pass
    assert lost.left == 0 and mcu.core.state != "running" and not mcu.core.saw_on
    link.close()


@pytest.mark.parametrize("how", ["open", "with"])
def test_a_failed_open_closes_the_port_again(stepped, how):
    """An MCU that never answers: open() (and ``with McuLink``) raise handshake_failed with the port closed
    (before: left open, five fds a try until the cyclic GC found the port and the link holding each other)."""
    mcu = stepped()
    mcu.core.on_line = lambda line, now: None        # a dead MCU: reads, never answers
    mcu.core.on_lines = lambda lines, now: None
    mcu.core.take_output()
    link = McuLink(mcu.path, open_timeout_s=0.3)
    with pytest.raises(McuError) as e:
        if how == "open":
            link.open()
        else:
            with link:
                pass
    assert e.value.code == "handshake_failed" and not link.port.is_open


class SlowRepliesMcu(SteppedMcu):
    """The MCU's frames reach the host ``delay_s`` late (a loaded host, a serial server far off)."""

    def __init__(self, delay_s: float):
        super().__init__()
        self.delay_s = delay_s
        self.held: list[tuple[float, bytes]] = []

    def send(self, frames: list[bytes], now: float) -> None:
        self.held += [(now + self.delay_s, f) for f in frames]
        while self.held and self.held[0][0] <= now:
            os.write(self.master, self.held.pop(0)[1])


def test_the_stop_repeats_end_when_the_round_trip_is_longer_than_the_repeat():
    """The answer to the first STOP's Q (or a later one) ends them: the latest repeat's would always be
    overtaken by the next repeat, and the host would repeat STOP for as long as nothing else happened."""
    mcu = SlowRepliesMcu(delay_s=0.15)
    try:
        link = McuLink(mcu.path, open_timeout_s=3.0)
        link.connect()
        pump_until(link, mcu, lambda: link.handshake_done, 3.0)
        link.begin_clear()
        pump_until(link, mcu, lambda: link.clear_done, 3.0)
        link.start_job(five_curve_job(points=40))
        pump_until(link, mcu, lambda: mcu.core.state == "running", 3.0)
        link.stop()
        pump(link, mcu, 1.0)
        assert mcu.core.state == "stopped" and link.status.state == "stopped"
        sent = link.counters["stops_sent"]
        pump(link, mcu, 1.0)
        assert link.counters["stops_sent"] == sent and sent <= 4, sent  # before: one more every 100 ms
        link.close()
    finally:
        mcu.close()


def test_a_stop_while_start_job_prepares_the_job_is_not_overwritten_by_it(stepped):
    """stop() from another thread inside start_job's checks: the job must not start after it."""
    mcu = stepped()
    link = cleared_link(mcu)
    prepare = link.prepare_job

    def stopped_meanwhile(job):
        out = prepare(job)
        link.stop()
        return out

    link.prepare_job = stopped_meanwhile
    with pytest.raises(McuError) as e:
        link.start_job(five_curve_job(points=10))
    assert e.value.code == "mcu_busy" and "STOP" in e.value.message
    pump(link, mcu, 0.5)
    assert mcu.executed == [] and mcu.core.state != "running"
    link.prepare_job = prepare
    link.start_job(five_curve_job(job_id=8, points=10))  # the next start, with no STOP in it, goes
    pump_until(link, mcu, lambda: len(mcu.executed) > 0, 3.0)
    assert mcu.executed
    link.close()


def test_a_socket_port_whose_peer_drops_the_connect_gives_up_within_its_budget():
    """A serial server that does not answer must not hold the caller's loop for pyserial's own 5 s."""
    import socket
    from collections import Counter

    from firmware_protocol.port import SOCKET_CONNECT_TIMEOUT_S, Port

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(0)
    port = srv.getsockname()[1]
    held = []
    try:
        for _ in range(4):  # fill the accept queue: later attempts are dropped, a connect waits
            s = socket.socket()
            s.setblocking(False)
            try:
                s.connect(("127.0.0.1", port))
            except BlockingIOError:
                pass
            held.append(s)
        time.sleep(0.1)
        p = Port(f"socket://127.0.0.1:{port}", 115200, counters=Counter(), on_lost=lambda e: None)
        t = time.monotonic()
        opened = p.try_reopen(time.monotonic(), force=True)
        took = time.monotonic() - t
        p.close()
        assert took < SOCKET_CONNECT_TIMEOUT_S + 0.25, took  # before: 5 s
        assert not opened or took < 0.05  # a kernel that took the attempt after all: it was quick
    finally:
        for s in held:
            s.close()
        srv.close()


def test_a_link_whose_mcu_fell_silent_is_not_connected_though_still_open(stepped):
    """What the status map's "MCU connected" shows: the link reports the silence once and stays open."""
    mcu = stepped()
    link = cleared_link(mcu)
    assert link.connected
    with pytest.raises(McuError) as e:
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            link.poll(0.01)  # the MCU is never stepped again: silent
    assert e.value.code == "link_timeout"
    assert not link.connected
    pump(link, mcu, 0.5)  # it speaks again
    assert link.connected
    link.close()
    assert not link.connected
