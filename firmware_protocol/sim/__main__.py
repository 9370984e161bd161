"""The simulated MCU on a real pty: ``python -m firmware_protocol.sim [options]``.

Prints the path of the pty it serves on its first stdout line and runs until
killed (SIGTERM/SIGINT). SIGUSR1 "yanks the cable": the pty is closed and a
new one opened (its path is printed; with ``--link`` a stable symlink follows
it), so a host sees its port vanish and can reconnect.

The pty itself is not rate limited; the simulator paces both directions at
``--baud`` (default 115200, 10 bits per byte) so timings are those of a real
UART. The execution log (``--exec-log``) has one JSON line per executed
segment: job_id, curve, segment, x_mm, y_mm, z_mm, saw_on, wall_s.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import select
import signal
import sys
import time
import tty

from ..codec import LineSplitter, is_boot_id
from ..job import CURVE_NAMES
from .core import McuCore, SimConfig
from .motion import JUNCTION_DEVIATION_MM
from .wire import Noise, Wire


def _segment(text: str) -> int | str:
    """A one-shot fault's place: a job segment K >= 0, or a curve G1..G5 (its middle segment)."""
    if text in CURVE_NAMES:
        return text
    try:
        k = int(text)
    except ValueError:
        k = -1
    if k < 0:
        raise argparse.ArgumentTypeError(f"expected a segment K >= 0 or a curve G1..G5, got {text!r}")
    return k


def _hex8(text: str) -> str:
    """A boot id as the wire carries it (PROTOCOL.md §2: 8 upper-case hex digits)."""
    if not is_boot_id(text):
        raise argparse.ArgumentTypeError(f"{text!r} is not 8 upper-case hex digits (e.g. C0FFEE01)")
    return text


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m firmware_protocol.sim", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--time-scale", type=float, default=1.0, help="simulated seconds per wall second")
    p.add_argument("--exec-log", help="append one JSON line per executed segment to this file")
    p.add_argument("--corrupt", type=float, default=0.0, help="per-byte corruption probability, both directions")
    p.add_argument("--drop", type=float, default=0.0, help="per-frame drop probability, both directions")
    p.add_argument("--duplicate", type=float, default=0.0, help="per-frame duplication probability, both directions")
    p.add_argument("--delay-ms", type=float, default=0.0, help="extra line latency each way")
    # K: the job's segment K (0-based); Gk: the middle segment of curve Gk, in whichever job first runs it
    p.add_argument("--reset-at-segment", type=_segment, help="reboot the MCU when segment K (or mid-Gk) starts; once")
    p.add_argument("--stall-at-segment", type=_segment, help="an axis stalls halfway through segment K (or mid-Gk); once")
    p.add_argument("--idle-at-segment", type=_segment, help="drop the job and report idle when segment K (or mid-Gk) "
                   "starts; once")
    p.add_argument("--mute-at-segment", type=_segment, help="transmit nothing for --mute-s once segment K (or mid-Gk) "
                   "starts; once")
    p.add_argument("--mute-s", type=float, default=3.0, help="how long --mute-at-segment stays silent (wall s)")
    p.add_argument("--baud", type=int, default=115200, help="modelled line rate (0: unpaced)")
    p.add_argument("--buffer", type=int, default=32, help="queue slots advertised to the host")
    p.add_argument("--watchdog-ms", type=float, default=1000.0)
    p.add_argument("--status-ms", type=float, default=100.0)
    p.add_argument("--spinup-ms", type=float, default=300.0, help="saw spin-up, simulated ms")
    p.add_argument("--junction-deviation-mm", type=float, default=JUNCTION_DEVIATION_MM,
                   help="corner speed limit of the look-ahead planner (GRBL's $11)")
    p.add_argument("--boot-id", type=_hex8, help="8 hex digits (default random)")
    p.add_argument("--seed", type=int, help="seed for noise and boot ids")
    p.add_argument("--link", help="keep a symlink at this path pointing to the current pty")
    return p


class PtyServer:
    def __init__(self, core: McuCore, baud: int, latency_s: float, rx_noise: Noise,
                 tx_noise: Noise, link: str | None):
        self.core = core
        self.rx_wire, self.tx_wire = Wire(baud, latency_s), Wire(baud, latency_s)
        self.rx_noise, self.tx_noise = rx_noise, tx_noise
        self.splitter = LineSplitter()
        self.link = link
        self.unplug = False
        self.running = True
        self._open_pty()

    def _open_pty(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.master)
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        # The slave stays open here too: without it the master reads EIO whenever the host closes.
        self.path = os.ttyname(self.slave)
        if self.link:
            tmp = f"{self.link}.tmp{os.getpid()}"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(self.path, tmp)
            os.replace(tmp, self.link)

    def _replug(self) -> None:
        os.close(self.master)
        os.close(self.slave)
        self.splitter.reset()
        self.rx_wire.clear()
        self.tx_wire.clear()
        self._open_pty()
        print(self.link or self.path, flush=True)
        print(f"sim: cable yanked, now on {self.path}", file=sys.stderr, flush=True)

    def run(self) -> None:
        reboots = self.core.reboots
        state = None
        last_t = time.monotonic()
        while self.running:
            if self.unplug:
                self.unplug = False
                self._replug()
            now = time.monotonic()
            if now - last_t > 0.25:       # the machine running us is overloaded: say so, since the
                # backlog is then paced from now and may trip the watchdog or the host's time-out
                print(f"sim: loop stalled {1000 * (now - last_t):.0f} ms", file=sys.stderr, flush=True)
            last_t = now
            wake = self.core.next_deadline(now)
            for w in (self.rx_wire, self.tx_wire):
                t = w.next_t()
                if t is not None:
                    wake = min(wake, t)
            timeout = min(0.05, max(0.001, wake - now))
            try:
                readable, _, _ = select.select([self.master], [], [], timeout)
            except InterruptedError:
                continue
            now = time.monotonic()
            if readable:
                try:
                    self.rx_wire.push(os.read(self.master, 4096), now)
                except OSError as err:
                    if err.errno not in (errno.EAGAIN, errno.EIO):
                        raise
            data = self.rx_noise.corrupt_bytes(self.rx_wire.pop_ready(now))
            # one pass: the ACKs its lines earn go out merged (PROTOCOL.md §6)
            self.core.on_lines([copy for line in self.splitter.feed(data) for copy in self.rx_noise.frames(line)], now)
            self.core.tick(now)
            if self.core.reboots != reboots:
                reboots = self.core.reboots
                self.splitter.reset()     # a rebooted UART forgets the half line it had
            if self.core.state != state:
                state = self.core.state
                print(f"sim: state {state} fault {self.core.fault} boot {self.core.boot_id}",
                      file=sys.stderr, flush=True)
            for frame in self.core.take_output():
                for copy in self.tx_noise.frames(frame):
                    self.tx_wire.push(self.tx_noise.corrupt_bytes(copy), now)
            out = self.tx_wire.pop_ready(now)
            if out:
                # What the pty does not take (all of it, or the tail of a partial write) is lost, as a
                # UART's bytes are when the host's receive buffer is full: the periodic STA repeats the state.
                try:
                    os.write(self.master, out)
                except OSError as err:       # nobody listening and the pty is full: bytes go nowhere
                    if err.errno not in (errno.EAGAIN, errno.EIO):
                        raise

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass
        if self.link and os.path.islink(self.link):
            os.unlink(self.link)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    log_file = open(args.exec_log, "a", buffering=1) if args.exec_log else None

    def exec_log(record: dict) -> None:
        if log_file:
            log_file.write(json.dumps(record | {"wall_s": round(time.time(), 6)}) + "\n")

    cfg = SimConfig(buffer_slots=args.buffer, watchdog_s=args.watchdog_ms / 1000,
                    status_s=args.status_ms / 1000, time_scale=args.time_scale,
                    saw_spinup_s=args.spinup_ms / 1000, boot_id=args.boot_id,
                    junction_deviation_mm=args.junction_deviation_mm,
                    reset_at_segment=args.reset_at_segment, stall_at_segment=args.stall_at_segment,
                    idle_at_segment=args.idle_at_segment, mute_at_segment=args.mute_at_segment,
                    mute_s=args.mute_s,
                    seed=args.seed)
    seed = args.seed
    try:
        rx = Noise(args.corrupt, args.drop, args.duplicate, None if seed is None else seed + 1)
        tx = Noise(args.corrupt, args.drop, args.duplicate, None if seed is None else seed + 2)
    except ValueError as err:
        print(f"sim: {err}", file=sys.stderr)
        return 2
    server = PtyServer(McuCore(cfg, time.monotonic(), exec_log), args.baud,
                       args.delay_ms / 1000, rx, tx, args.link)

    def _stop(signum, frame):
        server.running = False

    def _unplug(signum, frame):
        server.unplug = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGUSR1, _unplug)
    print(args.link or server.path, flush=True)
    try:
        server.run()
    finally:
        server.close()
        print(f"sim: noise host->mcu {dict(rx.counts)} mcu->host {dict(tx.counts)}",
              file=sys.stderr, flush=True)
        if log_file:
            log_file.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
