"""What Linux and CPython offer to keep the 1 kHz loop on time, each step optional.

Without SCHED_FIFO a Python loop's lateness under load is in milliseconds; FIFO + mlockall + a
frozen GC + /dev/cpu_dma_latency held at 0 + the sleep-then-spin wake-up bring it to the tens
of microseconds (docs/jiwy.md and ``make bench`` have the numbers). Each step that is not
permitted (no CAP_SYS_NICE, RLIMIT_MEMLOCK too small, no access to the device) becomes one
warning line and the daemon runs on: an engineer's laptop must be able to run jiwyd on the
simulator.

Call ``enter_realtime`` from the loop's own thread, after every other thread (Zenoh's, the
status publisher) has been started: threads inherit the scheduling policy of their creator, and
Zenoh's runtime threads must not run at FIFO priority next to the loop.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import os
import struct
import sys
import threading
from dataclasses import dataclass, field

MCL_CURRENT, MCL_FUTURE, MCL_ONFAULT = 1, 2, 4
DMA_LATENCY_DEVICE = "/dev/cpu_dma_latency"


@dataclass
class RealtimeState:
    """What was achieved, for the status message, plus the resources to give back."""

    fifo_priority: int | None = None
    cpu: int | None = None
    memory_locked: bool = False
    dma_latency_fd: int | None = None
    gc_frozen: bool = False
    switch_interval_s: float | None = None
    others_moved: int = 0  # the process's other threads moved off the loop's CPU
    warnings: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, object]:
        return {
            "fifo_priority": self.fifo_priority,
            "cpu": self.cpu,
            "threads_moved_off_cpu": self.others_moved,
            "memory_locked": self.memory_locked,
            "dma_latency_0": self.dma_latency_fd is not None,
            "gc_frozen": self.gc_frozen,
            "warnings": list(self.warnings),
        }


def enter_realtime(
    priority: int | None = 80,
    cpu: int | None = None,
    lock_memory: bool = True,
    dma_latency: bool = True,
    freeze_gc: bool = True,
    switch_interval_s: float | None = 5e-6,
) -> RealtimeState:
    """Apply what is asked and permitted to the calling thread and the process."""
    st = RealtimeState()
    if switch_interval_s:
        # A loop waking while another thread holds the GIL waits one switch interval before
        # CPython asks the holder to drop it (the default 5 ms is five periods). Measured with
        # the service thread at work, 10 s runs: p99.9 lateness 84-147 us at 100 us, 2-32 us
        # at 5 us. The loop itself raises it while it runs (FixedRateLoop, hold_gil).
        sys.setswitchinterval(switch_interval_s)
        st.switch_interval_s = switch_interval_s
    if cpu is not None and cpu >= 0:
        allowed = os.sched_getaffinity(0)
        try:
            os.sched_setaffinity(0, {cpu})  # pid 0 = the calling thread on Linux
            st.cpu = cpu
        except (OSError, ValueError) as exc:
            st.warnings.append(f"CPU affinity {cpu} not set: {_why(exc)}")
        else:
            st.others_moved = _move_other_threads(allowed - {cpu})
    if priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            st.fifo_priority = priority
        except (OSError, AttributeError) as exc:
            st.warnings.append(
                f"SCHED_FIFO {priority} not permitted ({_why(exc)}): needs CAP_SYS_NICE or "
                "LimitRTPRIO; running at normal priority"
            )
    if lock_memory:
        problem = _mlockall()
        if problem:
            st.warnings.append(
                f"memory not locked ({problem}): needs CAP_IPC_LOCK or "
                "LimitMEMLOCK=infinity; page faults may stall the loop"
            )
        else:
            st.memory_locked = True
    if dma_latency:
        try:
            fd = os.open(DMA_LATENCY_DEVICE, os.O_WRONLY | os.O_CLOEXEC)
            os.write(fd, struct.pack("i", 0))
            st.dma_latency_fd = fd  # the request holds only while the file stays open
        except OSError as exc:
            st.warnings.append(
                f"{DMA_LATENCY_DEVICE} not held at 0: {_why(exc)}; deep CPU "
                "idle states may add wake-up latency"
            )
    if freeze_gc:
        # Move everything allocated so far out of the collector's sight and stop automatic
        # collections: a gen-2 collection holds the GIL for milliseconds. The loop allocates
        # only acyclic tuples and floats, which reference counting frees.
        gc.collect()
        gc.freeze()
        gc.disable()
        st.gc_frozen = True
    return st


def boost_helper(priority: int | None) -> bool:
    """Lift the calling (helper) thread to a low SCHED_FIFO priority; whether it now has it.

    The GIL has no priority inheritance: a helper holding it that is preempted by some other
    process's work would keep the FIFO loop waiting for milliseconds. At a FIFO priority below
    the loop's, ordinary load cannot preempt it mid-bytecode."""
    if not priority:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError:
        return False
    return True


def leave_realtime(st: RealtimeState) -> None:
    """Give back what holds system-wide effect (the DMA latency request); back to SCHED_OTHER."""
    if st.dma_latency_fd is not None:
        os.close(st.dma_latency_fd)
        st.dma_latency_fd = None
    if st.fifo_priority is not None:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        st.fifo_priority = None
    if st.gc_frozen:
        gc.enable()
        gc.unfreeze()
        st.gc_frozen = False


def _move_other_threads(cpus: set[int]) -> int:
    """Every other thread of the process (Zenoh's runtime, the service thread) onto ``cpus``;
    how many were moved. On the loop's CPU a helper holding the GIL is preempted by the loop
    at its wake-up, and the loop then waits for the GIL it cannot take back until the helper
    runs again. Threads created later inherit their creator's CPUs, so they stay off too."""
    if not cpus:
        return 0  # a single CPU: nowhere to move them
    me, moved = threading.get_native_id(), 0
    for tid in os.listdir("/proc/self/task"):
        if int(tid) == me:
            continue
        with contextlib.suppress(OSError):  # a thread that has exited, or not ours to move
            os.sched_setaffinity(int(tid), cpus)
            moved += 1
    return moved


def _mlockall() -> str | None:
    """Lock current and future pages as they are touched (MCL_ONFAULT where the kernel has it,
    so Zenoh's thread stacks and arenas are not all faulted in up front)."""
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    for flags in (MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT, MCL_CURRENT | MCL_FUTURE):
        if libc.mlockall(flags) == 0:
            return None
        err = ctypes.get_errno()
        if err != 22:  # EINVAL: kernel without MCL_ONFAULT, try the classic flags
            return os.strerror(err)
    return os.strerror(ctypes.get_errno())


def _why(exc: BaseException) -> str:
    return exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
