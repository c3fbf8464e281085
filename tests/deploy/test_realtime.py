"""hound_deploy.realtime: the CPU wake-up latency hold, against the running kernel."""

import os

import pytest

from hound_deploy.realtime import CPU_LATENCY_DEVICE, CpuLatencyHold, cpu_latency_limit_us

writable = pytest.mark.skipif(not os.access(CPU_LATENCY_DEVICE, os.W_OK),
                              reason=f"{CPU_LATENCY_DEVICE} not writable here (needs root)")


@writable
def test_the_hold_sets_the_kernel_limit_and_releases_it_on_close():
    before = cpu_latency_limit_us()
    assert before is not None and before > 0
    with CpuLatencyHold(0) as hold:
        assert hold.held and hold.warning is None
        assert cpu_latency_limit_us() == 0  # the kernel's aggregate: our request is the strictest
    assert not hold.held
    assert cpu_latency_limit_us() == before
    hold.close()  # twice is harmless


def test_an_unusable_device_is_a_warning_not_an_error(tmp_path):
    hold = CpuLatencyHold(0, path=str(tmp_path / "missing"))
    assert not hold.held
    assert "CPU latency not held at 0 µs" in hold.warning and "No such file" in hold.warning
    hold.close()


def test_a_negative_limit_is_refused():
    with pytest.raises(ValueError, match=">= 0"):
        CpuLatencyHold(-1)


def _fifo_permitted() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except OSError:
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


@pytest.mark.skipif(not _fifo_permitted(), reason="SCHED_FIFO not permitted here (needs root or an rtprio limit)")
def test_threads_started_by_a_fifo_loop_run_just_below_it():
    import threading

    from hound_deploy.realtime import below_creator, configure, normal_priority, scheduler_name

    seen = {}

    def child(levels):
        below_creator(levels)
        seen[levels] = scheduler_name()

    def loop():
        assert configure(80) == []
        seen["loop"] = scheduler_name()
        for levels in (1, 2, 90):
            t = threading.Thread(target=child, args=(levels,))
            t.start()
            t.join()
        normal_priority()

    t = threading.Thread(target=loop)
    t.start()
    t.join()
    assert seen == {"loop": "SCHED_FIFO 80", 1: "SCHED_FIFO 79", 2: "SCHED_FIFO 78", 90: "SCHED_FIFO 1"}
    # started by a normal thread, a thread keeps the default scheduler
    t = threading.Thread(target=child, args=(1,))
    t.start()
    t.join()
    assert seen[1] == "SCHED_OTHER"


two_cpus = pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two CPUs")


@two_cpus
def test_the_loop_gets_a_cpu_of_its_own_and_gives_it_back():
    import threading

    from hound_deploy.realtime import LoopCpu

    allowed = os.sched_getaffinity(0)
    last = max(allowed)
    started, done = threading.Event(), threading.Event()
    other = threading.Thread(target=lambda: (started.set(), done.wait(10)))
    other.start()
    started.wait()
    try:
        with LoopCpu(last) as reserved:
            assert reserved.cpu == last and reserved.warning is None
            assert os.sched_getaffinity(0) == {last}
            assert os.sched_getaffinity(other.native_id) == allowed - {last}
        assert reserved.cpu is None
        assert os.sched_getaffinity(0) == allowed and os.sched_getaffinity(other.native_id) == allowed
    finally:
        done.set()
        other.join()


@two_cpus
def test_another_process_keeps_off_the_loop_cpu_too():
    import subprocess
    import sys

    from hound_deploy.realtime import LoopCpu

    allowed = os.sched_getaffinity(0)
    last = max(allowed)
    child = subprocess.Popen([sys.executable, "-c", "import threading, time; "
                              "threading.Thread(target=time.sleep, args=(30,)).start(); print(1, flush=True)"],
                             stdout=subprocess.PIPE)
    try:
        child.stdout.readline()  # both of its threads run
        tids = [int(t) for t in os.listdir(f"/proc/{child.pid}/task")]
        assert len(tids) >= 2
        with LoopCpu(last, processes=(child.pid,)):
            assert all(os.sched_getaffinity(t) == allowed - {last} for t in tids)
        assert all(os.sched_getaffinity(t) == allowed for t in tids)
    finally:
        child.kill()
        child.wait()
    with LoopCpu(last, processes=(child.pid,)) as reserved:  # an ended process is no error
        assert reserved.cpu == last


@two_cpus
def test_auto_pins_only_a_fifo_loop():
    import threading

    from hound_deploy.realtime import LoopCpu, configure, normal_priority

    with LoopCpu("auto") as reserved:  # a normal-priority loop could wait behind its one CPU's work
        assert reserved.cpu is None and reserved.warning is None
    if not _fifo_permitted():
        pytest.skip("SCHED_FIFO not permitted here (needs root or an rtprio limit)")
    seen = {}

    def loop():
        configure(80)
        with LoopCpu("auto") as r:
            seen["cpu"], seen["affinity"] = r.cpu, os.sched_getaffinity(0)
        normal_priority()

    t = threading.Thread(target=loop)
    t.start()
    t.join()
    assert seen == {"cpu": max(os.sched_getaffinity(0)), "affinity": {max(os.sched_getaffinity(0))}}


def test_a_cpu_the_process_may_not_use_is_a_warning():
    from hound_deploy.realtime import LoopCpu

    allowed = os.sched_getaffinity(0)
    reserved = LoopCpu(max(allowed) + 1)
    assert reserved.cpu is None and "not one this process may use" in reserved.warning
    assert os.sched_getaffinity(0) == allowed
    assert LoopCpu(None).cpu is None and LoopCpu(None).warning is None
