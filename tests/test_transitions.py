"""The table of transitions (``procedure.transitions``): every edge the calibration's table lists is
taken by some run, ``_enter`` refuses an edge it does not list (a bug: the runner puts the device
back and ends in ``InternalError``, exit 70), and the README shows the table as the code has it.

One calibration is stepped by hand on the simulator (virtual time) and the machine copied as each
phase asks for its first action; each copy is then struck as the runner would strike it (a device
error, the port lost, a reboot, a signal) and stepped to its end on echoed replies, which needs no
device. A short dry run, a device whose link cannot carry two outputs (error 12) and a solve that
refuses its solution take the edges the full run does not.
"""

import copy
import os
import tempfile

import pytest

from vnhost.device import Device
from vnhost.errors import DeviceError, InternalError, PortError, VnhostError
from vnhost.procedure import transitions
from vnhost.procedure.contract import PHASES, Done, Listen, Options, Persist, Prompt, Read, SaveBackup, Write
from vnhost.procedure.machine import Calibration
from vnhost.procedure.runner import Runner
from vnhost.procedure.transitions import CALIBRATE, TransitionError
from vnhost.sim.pipeline import effective

README = os.path.join(os.path.dirname(__file__), os.pardir, "README.md")


def _sim(query="seed=4"):
    return Device.open("vnsim://?speed=max&" + query)


def _taken(machine):
    """The (before, after) of every transition the machine took, from its "phase ..." events."""
    phases = [None] + [what[len("phase "):] for _, what in machine.events if what.startswith("phase ")]
    return set(zip(phases, phases[1:]))


def _answer(device, action):
    """What the device answers ``action`` with (the runner's work, stepped by hand)."""
    try:
        return _answered(device, action)
    except VnhostError as exc:
        return {"reply": exc}


def _answered(device, action):
    if isinstance(action, Read):
        return {"reply": device.read_optional(action.cls)}
    if isinstance(action, Write):
        return {"reply": device.write_register(action.value, verify=action.verify)}
    if isinstance(action, Persist):
        device.write_settings()
        return {"reply": True}
    if isinstance(action, SaveBackup):
        return {"reply": os.devnull}
    if isinstance(action, Listen):
        clock, got = device.clock, []
        end = clock.now() + action.seconds
        while clock.now() < end:
            message = device.read_async(timeout=0.1)
            if message is not None:
                got.append(message)
        return {"messages": got}
    return {"answer": None}


def _drive(machine, device, on_phase=None):
    """Step ``machine`` on ``device`` to its end; ``on_phase(machine, action)`` is called as each phase
    asks for its first action, and may return an action to take instead. Returns the replies, in order."""
    action, seen, answers = machine.start(device.clock.now()), set(), []
    while not isinstance(action, Done):
        if machine.phase not in seen:
            seen.add(machine.phase)
            instead = on_phase(machine, action) if on_phase else None
            if instead is not None:
                action = instead
                continue
        kwargs = _answer(device, action)
        answers.append((action, kwargs))
        action = machine.step(device.clock.now(), **kwargs)
    return answers


def _echo(machine, action, now, steps=40):
    """Step a copied machine to its end on echoed replies (no device): a write reads back what was
    written, a read the value backed up, a listen hears nothing. After ``steps`` it is aborted (a
    collection that hears nothing would go on to its time limit), as a signal would."""
    for i in range(steps + 60):
        if isinstance(action, Done):
            return
        if i == steps:
            action = machine.abort(now) or action
            continue
        now += 0.01
        if isinstance(action, Write):
            action = machine.step(now, reply=action.value)
        elif isinstance(action, Read):
            action = machine.step(now, reply=machine.saved.get(action.cls))
        elif isinstance(action, Persist):
            action = machine.step(now, reply=True)
        elif isinstance(action, SaveBackup):
            action = machine.step(now, reply=os.devnull)
        elif isinstance(action, Listen):
            action = machine.step(now + action.seconds, messages=[])
        elif isinstance(action, Prompt):
            action = machine.step(now, answer=None)
    raise AssertionError("the machine did not end")


def _strike(snapshot, how, now):
    """A copy of the machine (as a phase asked for its first action ``pending``) struck ``how``; the edges it took."""
    machine, pending = copy.deepcopy(snapshot)
    if how == "error":
        action = machine.step(now, reply=DeviceError(7, "injected"))
    elif how == "lost":
        action = machine.step(now, reply=PortError("the port is gone"))
    elif how == "reboot":
        action = machine.device_rebooted(now) or pending
    else:
        action = machine.abort(now) or pending
    _echo(machine, action, now)
    return _taken(machine)


@pytest.fixture(scope="module")
def full_run():
    """A calibration stepped by hand, and a copy of the machine as each phase asked for its first action."""
    device = _sim()
    machine = Calibration(Options(), port="vnsim")
    snapshots = {}

    def keep(m, action):
        snapshots[m.phase] = copy.deepcopy((m, action))
    answers = _drive(machine, device, keep)
    assert machine.report()["status"] == "passed"
    return machine, snapshots, answers, device.clock.now()


def test_every_phase_is_in_the_table_and_every_phase_may_end():
    assert set(CALIBRATE) - {None} == set(PHASES)
    for phase, nexts in CALIBRATE.items():
        assert set(nexts) <= set(PHASES)
        assert phase in (None, "done") or "done" in nexts, phase
    for table in (transitions.APPLY, transitions.WRITEBACK, transitions.RECORD):
        assert table[None] == ("backup",) and table["rollback"] == ("done",) and table["done"] == ()


def test_every_transition_the_table_lists_is_taken_by_some_run(full_run):
    machine, snapshots, answers, now = full_run
    taken = _taken(machine)
    for phase, snapshot in snapshots.items():
        for how in ("error", "lost", "reboot", "abort"):
            taken |= _strike(snapshot, how, now)
    # a dry run, rebooted once in collection, whose three seconds are too few for a solution
    dry = Calibration(Options(dry_run=True, timeout=3))
    rebooted = []

    def reboot_once(m, action):
        if m.phase == "collect" and not rebooted:
            rebooted.append(1)
            return m.device_rebooted(m._phase_started)
    _drive(dry, _sim("seed=2&motion_start=0"), reboot_once)
    assert dry.report()["status"] == "failed" and rebooted
    taken |= _taken(dry)
    # a link that cannot carry the ASCII output beside the binary one (error 12): the stream starts again
    # (struck as it begins: what it wrote to listen is written back), or aborted once it is prepared
    linked, streaming = Calibration(Options()), []

    def strike(m, action):
        if m.phase == "stream":
            streaming.append(copy.deepcopy((m, action)))
        return m.abort(m._phase_started) if m.phase == "reset" else None
    _drive(linked, _sim("seed=3&ascii_output=0&binary_output=1,4,01,0109"), strike)
    assert linked.binary_paused and linked.report()["status"] == "aborted"
    taken |= _taken(linked) | _strike(streaming[0], "abort", now)
    # a solve that refuses its solution (predicted over --max-predicted): rolled back
    stopped, pending = copy.deepcopy(snapshots["stop"])
    stopped.options.max_predicted = 1e-6
    replies = [kwargs for action, kwargs in answers if action == pending]
    _echo(stopped, stopped.step(now, **replies[0]), now)   # register 47 read back as backed up, then the solve
    assert stopped.failure.reason == "heading_uncertain"
    taken |= _taken(stopped)
    assert taken - transitions.edges(CALIBRATE) == set()           # _enter let nothing else through
    assert transitions.edges(CALIBRATE) - taken == set()           # and every listed edge was taken


def test_enter_refuses_a_transition_the_table_does_not_list():
    machine = Calibration(Options())
    with pytest.raises(TransitionError, match="'collect' may not follow None"):
        machine._enter("collect", 0.0)
    machine._enter("identify", 0.0)
    with pytest.raises(TransitionError, match="'persist' may not follow 'identify'"):
        machine._enter("persist", 0.0)
    assert machine.phase == "identify"


def test_an_unlisted_transition_is_a_bug_the_device_is_put_back_after(monkeypatch):
    """In production: the runner treats it as every bug, the registers written back first (exit 70)."""
    table = dict(CALIBRATE, prepare=("prepare", "rollback", "done"))   # "reset" no longer listed after "prepare"
    monkeypatch.setattr(Calibration, "TRANSITIONS", table)
    device = _sim()
    engine = device.serial.sim
    before = effective(engine.regs[23], engine.regs[44], engine.regs[47], engine.generation)
    with pytest.raises(InternalError, match="TransitionError.*'reset' may not follow 'prepare'.*put back as found"):
        Runner(device, Options(), tempfile.mkdtemp()).run()
    after = effective(engine.regs[23], engine.regs[44], engine.regs[47], engine.generation)
    assert all(abs(a - b).max() < 2e-5 for a, b in zip(before, after))


def test_the_readme_shows_the_calibrations_table_as_the_code_has_it():
    with open(README) as f:
        text = f.read()
    assert transitions.markdown(CALIBRATE) in text, "the README's table of transitions differs from the code's:\n" + \
        transitions.markdown(CALIBRATE)


def _every_action(machine, device):
    """Step ``machine`` on ``device`` to its end, with a copy of it as it asked for each action."""
    action, copies = machine.start(device.clock.now()), []
    while not isinstance(action, Done):
        copies.append(copy.deepcopy((machine, action)))
        action = machine.step(device.clock.now(), **_answer(device, action))
    return copies


@pytest.mark.parametrize("table", ["APPLY", "WRITEBACK", "RECORD"])
def test_the_other_transactions_take_every_edge_of_their_tables(table):
    """vnhost apply, register write / restore / recovery, and record: each run struck at every action."""
    import numpy as np
    from vnhost.procedure.apply import Apply
    from vnhost.procedure.writeback import Writeback
    from vnhost.record import Recording
    from vnhost.registers import MagCompensation
    device = _sim("seed=5")
    info = device.identify()
    value = MagCompensation(C=((1.02, 0.0, 0.0), (0.0, 0.98, 0.0), (0.0, 0.0, 1.0)), B=(0.05, -0.03, 0.02))
    make = {"APPLY": lambda flash: Apply(np.array(value.C), np.array(value.B), info, persist=flash),
            "WRITEBACK": lambda flash: Writeback(info, [MagCompensation], lambda current: ([value], None),
                                                 "register write", flash=flash),
            "RECORD": lambda flash: Recording(info, 1.0)}[table]
    taken = set()
    for flash in (True, False):
        machine = make(flash)
        copies = _every_action(machine, device)
        assert machine.report()["status"] == "passed", machine.report()
        taken |= _taken(machine)
        for snapshot in copies:
            for how in ("error", "lost", "abort"):
                taken |= _strike(snapshot, how, device.clock.now())
    edges = transitions.edges(getattr(transitions, table))
    assert taken - edges == set() and edges - taken == set()
