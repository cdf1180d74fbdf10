"""Tier 2: the three slave classes instantiated directly, without building an FMU."""
from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from components.cdpr_pid import CdprPid
from components.cdpr_plant import CdprPlant
from components.cdpr_reference import CdprReference
from components.physics import reference as ref_physics


def make(cls, **values):
    slave = cls(instance_name=f"test_{cls.__name__}")
    slave.setup_experiment(0.0)
    setn(slave, values)
    return slave


def vr(slave, name):
    return next(v.value_reference for v in slave.vars.values() if v.name == name)


def setn(slave, mapping):
    """Set variables by FMI name, through the slave's typed setters."""
    for name, value in mapping.items():
        var = next(v for v in slave.vars.values() if v.name == name)
        setter = {"Real": slave.set_real, "Integer": slave.set_integer,
                  "Boolean": slave.set_boolean}[type(var).__name__]
        setter([var.value_reference], [value])


def get(slave, name):
    return slave.get_real([vr(slave, name)])[0]


def messages(slave):
    out = [(m.status.name, m.msg) for m in slave.log_queue]
    slave.log_queue.clear()
    return out


def initialized_plant(**params):
    plant = make(CdprPlant)
    setn(plant, params)
    plant.enter_initialization_mode()
    plant.exit_initialization_mode()
    return plant


def hold_torques(plant):
    """Torques that balance the cable tensions at rest."""
    for i in (1, 2, 3):
        plant.set_real([vr(plant, f"zeta[{i}]")], [0.05 * get(plant, f"tau[{i}]")])


# --- plant ---------------------------------------------------------------------------------
def test_plant_starts_at_rest_at_the_static_equilibrium():
    plant = initialized_plant()
    x = [get(plant, f"x[{i}]") for i in (1, 2, 3)]
    np.testing.assert_allclose(np.subtract(x, [1.0, -1.0, 0.25]) * 1e3, [-4.43, -0.96, -8.34], atol=0.01)
    hold_torques(plant)
    for k in range(100):
        assert plant.do_step(k * 1e-3, 1e-3)
    # Torques equal to r * tension hold everything still: the start is a true rest state.
    assert max(abs(get(plant, f"v[{i}]")) for i in (1, 2, 3)) < 1e-9


@pytest.mark.parametrize("name, value, text", [
    ("m", -1.0, "m = -1.0"), ("r[2]", 0.0, "r[2] = 0.0"), ("d_cable", 0.0, "d_cable = 0.0"),
    ("J[1]", -1e-3, "J[1] = -0.001"), ("f_v[3]", -1.0, "f_v[3] = -1.0")])
def test_plant_refuses_an_out_of_range_parameter(name, value, text):
    plant = make(CdprPlant)
    plant.set_real([vr(plant, name)], [value])
    plant.exit_initialization_mode()  # must not raise: pythonfmu would turn it into fmi2Fatal
    assert any(s == "error" and "initialization failed" in m and text in m
               for s, m in messages(plant))
    assert plant.do_step(0.0, 1e-3) is False
    assert any(text in m for _, m in messages(plant))


def test_plant_refuses_collinear_exit_points():
    plant = make(CdprPlant)
    for i, xyz in enumerate([(0.0, 0.0, 3.5), (1.0, 0.0, 3.5), (2.0, 0.0, 3.5)], start=1):
        for j, c in enumerate(xyz, start=1):
            plant.set_real([vr(plant, f"b[{i},{j}]")], [c])
    plant.exit_initialization_mode()
    assert any(s == "error" and "collinear" in m for s, m in messages(plant))
    assert plant.do_step(0.0, 1e-3) is False


def test_plant_refuses_to_leave_the_region_below_the_exit_points():
    plant = initialized_plant()
    plant.set_real([vr(plant, "f_ext[3]")], [5000.0])  # 25 g upwards
    t, ok = 0.0, True
    for k in range(2000):
        ok = plant.do_step(k * 1e-3, 1e-3)
        if not ok:
            t = k * 1e-3
            break
    assert not ok
    assert any("left the region below the exit points" in m and f"t = {t!r}" in m
               for _, m in messages(plant))
    assert get(plant, "x[3]") < 3.5  # the refused step did not publish a state above them


def test_plant_warns_once_per_slack_episode():
    plant = initialized_plant()
    messages(plant)
    plant.set_real([vr(plant, "zeta[1]")], [-1.0])  # unwind cable 1 hard
    for k in range(200):
        assert plant.do_step(k * 1e-3, 1e-3)
    slack = [m for s, m in messages(plant) if s == "warning" and "cable 1 is slack" in m]
    assert len(slack) == 1
    assert get(plant, "tau[1]") == 0.0


def test_plant_state_save_and_restore_is_bit_identical():
    plant = initialized_plant()
    plant.set_real([vr(plant, "zeta[1]")], [6.0])
    for k in range(10):
        plant.do_step(k * 1e-3, 1e-3)
    state = plant._get_fmu_state()
    blob = CdprPlant._fmu_state_to_bytes(state)

    def run():
        out = []
        for k in range(10, 110):
            plant.set_real([vr(plant, "zeta[2]")], [1.5 + 0.01 * k])
            assert plant.do_step(k * 1e-3, 1e-3)
            out.append([get(plant, n) for n in ("x[1]", "x[2]", "x[3]", "q[2]", "tau[3]")])
        return out

    first = run()
    plant._set_fmu_state(state)
    second = run()
    plant._set_fmu_state(CdprPlant._fmu_state_from_bytes(blob))
    third = run()
    assert first == second == third


# --- reference -----------------------------------------------------------------------------
@pytest.mark.parametrize("model", range(4))
def test_reference_outputs_at_start(model):
    ref = make(CdprReference, model=model)
    ref.exit_initialization_mode()
    x = [get(ref, f"x_rg[{i}]") for i in (1, 2, 3)]
    assert x == pytest.approx([1.0, -1.0, 0.25], abs=1e-15)
    tau = [get(ref, f"tau_rg[{i}]") for i in (1, 2, 3)]
    assert tau == pytest.approx([133.73, 34.22, 68.44], abs=0.01)
    q = [get(ref, f"q_ref[{i}]") for i in (1, 2, 3)]
    if model == ref_physics.RIGID:
        assert q == [0.0, 0.0, 0.0]
    else:  # every elastic model winds in the static elongation at rest
        assert all(v > 0.0 for v in q)
    for k in range(100):
        assert ref.do_step(k * 1e-3, 1e-3)


def test_reference_reports_a_negative_tension_with_the_time():
    ref = make(CdprReference, model=1, R_helix=0.95, cond_max=1e9)
    ref.exit_initialization_mode()
    failed_at = None
    for k in range(15000):
        if not ref.do_step(k * 1e-3, 1e-3):
            failed_at = k
            break
    assert failed_at is not None
    text = [m for s, m in messages(ref) if s == "error"][-1]
    assert "tau_rg[" in text and "below tau_min" in text and f"t = {(failed_at + 1) * 1e-3:.6g} s" in text


def test_reference_reports_a_singular_start():
    ref = make(CdprReference, R_helix=0.0, p_t=0.0, beta0=0.0, beta1=0.0, beta2=3.5)
    ref.exit_initialization_mode()
    assert any(s == "error" and "t = 0 s" in m and "singular or ill-conditioned" in m
               for s, m in messages(ref))
    assert ref.do_step(0.0, 1e-3) is False


def test_reference_refuses_an_unknown_model():
    ref = make(CdprReference, model=7)
    ref.exit_initialization_mode()
    assert any("model = 7 is out of range [0, 3]" in m for _, m in messages(ref))


def test_reference_predictor_state_is_saved():
    ref = make(CdprReference, model=2)
    ref.exit_initialization_mode()
    for k in range(50):
        ref.do_step(k * 1e-3, 1e-3)
    state = CdprReference._fmu_state_from_bytes(CdprReference._fmu_state_to_bytes(ref._get_fmu_state()))
    runs = []
    for _ in range(2):
        ref._set_fmu_state(state)
        out = []
        for k in range(50, 150):
            ref.do_step(k * 1e-3, 1e-3)
            out.append([get(ref, f"x_model[{i}]") for i in (1, 2, 3)] + [get(ref, "q_ref[1]")])
        runs.append(out)
    assert runs[0] == runs[1]


# --- PID -----------------------------------------------------------------------------------
def test_pid_output_has_direct_feedthrough_and_integrates():
    pid = make(CdprPid)
    setn(pid, {"Kp[1]": 2.0, "Ki[1]": 0.5, "Kd[1]": 0.1})
    pid.exit_initialization_mode()
    setn(pid, {"q_ref[1]": 0.3, "q_m[1]": 0.1, "qd_ref[1]": 0.2, "qd_m[1]": 0.0, "zeta_ff[1]": 6.0})
    assert get(pid, "zeta_m[1]") == pytest.approx(6.0 + 2.0 * 0.2 + 0.1 * 0.2)  # no step yet
    assert pid.do_step(0.0, 0.01)
    assert get(pid, "zeta_m[1]") == pytest.approx(6.0 + 0.4 + 0.02 + 0.5 * 0.2 * 0.01)


def test_pid_torque_limit_with_anti_windup():
    pid = make(CdprPid, limit_torque=True)
    setn(pid, {"zeta_max[1]": 1.0})
    pid.exit_initialization_mode()
    setn(pid, {"q_ref[1]": 10.0})
    for k in range(100):
        pid.do_step(k * 0.01, 0.01)
    assert get(pid, "zeta_m[1]") == 1.0
    setn(pid, {"q_ref[1]": 0.0})
    # The integral stayed at 0 while saturated, so the torque drops at once to 0.
    assert get(pid, "zeta_m[1]") == 0.0


def test_outputs_are_computed_in_initialization_mode():
    """Initial unknowns can be read between enter and exit of initialization mode (libcosim
    does, to propagate start values through connections), and they follow the knowns."""
    ref = make(CdprReference, model=1)
    ref.enter_initialization_mode()
    q_ref = [get(ref, f"q_ref[{i}]") for i in (1, 2, 3)]
    zeta_rg = [get(ref, f"zeta_rg[{i}]") for i in (1, 2, 3)]
    assert all(q > 0.0 for q in q_ref) and get(ref, "l0[1]") == pytest.approx(3.5443617, abs=1e-7)
    plant = make(CdprPlant)
    setn(plant, {f"q_init[{i}]": q for i, q in zip((1, 2, 3), q_ref)})
    plant.enter_initialization_mode()
    x3 = get(plant, "x[3]")
    assert x3 == pytest.approx(0.25, abs=1e-12)  # the elasto-static start lands on x_rg(0)
    pid = make(CdprPid)
    pid.enter_initialization_mode()
    setn(pid, {f"zeta_ff[{i}]": z for i, z in zip((1, 2, 3), zeta_rg)})
    assert get(pid, "zeta_m[1]") == pytest.approx(zeta_rg[0])
    setn(plant, {"q_init[1]": 0.0})  # a known changed: the output follows
    assert get(plant, "x[3]") < x3
    for slave in (ref, plant, pid):
        slave.exit_initialization_mode()
        assert slave.failure is None
    assert get(plant, "x[3]") < x3


def test_the_predictors_start_at_the_start_time():
    ref = make(CdprReference, model=2)
    ref.setup_experiment(5.0)
    ref.exit_initialization_mode()
    x_model = [get(ref, f"x_model[{i}]") for i in (1, 2, 3)]
    x_rg = [get(ref, f"x_rg[{i}]") for i in (1, 2, 3)]
    # At rest at t0 the cables carry the rigid tensions of t0, which include m a_rg(t0): the
    # predicted pose is within the small dynamic stretch of x_rg(t0), not at x_rg(0) ~ 1 m away.
    assert max(abs(a - b) for a, b in zip(x_model, x_rg)) < 5e-3
    assert ref.do_step(5.0, 1e-3)


def test_an_unexpected_exception_never_leaves_the_slave():
    """pythonfmu turns an escaping exception into fmi2Fatal and may crash the host later."""
    plant = initialized_plant()
    plant._model.params = None  # sabotage: the next step hits a Python error inside the physics
    assert plant.do_step(0.0, 1e-3) is False
    assert plant.failure and "do_step failed" in plant.failure
    assert plant.do_step(0.0, 1e-3) is False  # and it stays refused, with the reason
    assert any("do_step failed" in m for _, m in messages(plant))
    fresh = initialized_plant()
    assert np.isnan(fresh.get_real([10**6])[0])  # an unknown value reference: logged, not raised
    assert fresh.failure is None and fresh.do_step(0.0, 1e-3)


def test_pid_state_includes_the_integral():
    pid = make(CdprPid)
    pid.exit_initialization_mode()
    setn(pid, {"q_ref[2]": 0.01})
    for k in range(10):
        pid.do_step(k * 1e-3, 1e-3)
    state = pid._get_fmu_state()
    after = []
    for _ in range(2):
        pid._set_fmu_state(state)
        for k in range(10, 110):
            pid.do_step(k * 1e-3, 1e-3)
        after.append(get(pid, "zeta_m[2]"))
    assert after[0] == after[1]
    assert after[0] != pytest.approx(3.0 * 0.01)  # the integral did contribute


# --- declared initial dependencies ------------------------------------------------------------
def _initial_unknowns(slave) -> dict:
    """Every initial unknown, read in initialization mode (each has a declaration)."""
    booleans = {v.name: v.value_reference for v in slave.vars.values()
                if type(v).__name__ == "Boolean"}
    return {name: (slave.get_boolean([booleans[name]])[0] if name in booleans else get(slave, name))
            for name in slave.table.initial_knowns}


def _other_value(slave, name):
    var = next(v for v in slave.vars.values() if v.name == name)
    kind = type(var).__name__
    if kind == "Boolean":
        return not slave.get_boolean([var.value_reference])[0]
    if kind == "Integer":
        meta = slave.table.meta[name]
        value = slave.get_integer([var.value_reference])[0]
        return value + 1 if value < meta.high else value - 1
    value = get(slave, name)
    return value + (abs(value) * 1e-3 or 1e-3)


def undeclared_initial_dependencies(cls, **operating_point) -> list:
    """(known, initial unknown) pairs where setting the known alone, in initialization mode,
    changes an initial unknown whose declaration leaves that known out."""
    base = make(cls, **operating_point)
    base.enter_initialization_mode()
    reference = _initial_unknowns(base)
    knowns = [n for n, m in base.table.meta.items() if m.causality in ("parameter", "input")]
    assert len(knowns) > 10
    found = []
    for known in knowns:
        slave = make(cls, **operating_point)
        slave.enter_initialization_mode()
        setn(slave, {known: _other_value(slave, known)})
        values = _initial_unknowns(slave)
        slave.exit_initialization_mode()
        assert slave.ready, (known, messages(slave))
        found += [(known, u) for u, v in values.items()
                  if v != reference[u] and known not in slave.table.initial_dependencies(u)]
    return found


@pytest.mark.parametrize("model", range(4))
@pytest.mark.parametrize("winch_ff", [False, True])
def test_reference_initial_unknowns_change_only_with_their_declared_knowns(model, winch_ff):
    """Every reference model and both feed-forwards: the exercise check sees the default only.
    The open-loop model's cable rates at t0 come from the helix, which starts at rest; R_helix
    and the start angle are moved so that damping and rates are exercised."""
    point = {"model": model, "winch_feedforward": winch_ff, "c_damp": 50.0, "a1": 0.3}
    assert undeclared_initial_dependencies(CdprReference, **point) == []


@pytest.mark.parametrize("limit", [False, True])
def test_pid_initial_unknowns_change_only_with_their_declared_knowns(limit):
    point = {"limit_torque": limit, "zeta_max[1]": 0.5, "q_ref[1]": 1.0, "q_m[2]": 0.2}
    assert undeclared_initial_dependencies(CdprPid, **point) == []


def test_plant_initial_unknowns_change_only_with_their_declared_knowns():
    point = {"f_ext[1]": 1.0, "zeta[2]": 0.3, "c_damp": 50.0, "q_init[3]": 0.01}
    assert undeclared_initial_dependencies(CdprPlant, **point) == []


def test_an_undeclared_initial_dependency_is_found():
    """The test above can fail: a declaration without Kp is caught on zeta_m."""
    from components.cdpr_pid import CdprPid as Pid

    class Forgetful(Pid):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            for i in (1, 2, 3):
                self.table.initial_knowns[f"zeta_m[{i}]"].remove(f"Kp[{i}]")

    found = undeclared_initial_dependencies(Forgetful, **{"q_ref[1]": 1.0})
    assert found == [("Kp[1]", "zeta_m[1]")]


def test_a_state_the_slave_cannot_use_is_refused_and_leaves_it_as_it_was():
    """Bytes that are not a state decode to None (the front end then refuses
    fmi2DeSerializeFMUstate); a restore of something that is not a state of this slave, or of
    another slave's state, answers False and changes nothing (fmi2SetFMUstate: fmi2Error)."""
    plant = make(CdprPlant)
    plant.enter_initialization_mode()
    plant.exit_initialization_mode()
    for k in range(5):
        assert plant.do_step(k * 1e-3, 1e-3)
    blob = CdprPlant._fmu_state_to_bytes(plant._get_fmu_state())
    for foreign in (b"garbage!", bytes(len(blob)), blob[:len(blob) // 2], b"{}", b"[1, 2]"):
        assert CdprPlant._fmu_state_from_bytes(foreign) is None, foreign[:20]
    before = CdprPlant._fmu_state_to_bytes(plant._get_fmu_state())
    pid_state = make(CdprPid)._get_fmu_state()
    for not_ours in (None, {"__vars__": {}}, pid_state):
        assert plant._set_fmu_state(not_ours) is False
        assert CdprPlant._fmu_state_to_bytes(plant._get_fmu_state()) == before
        assert plant.failure is None
    assert plant._set_fmu_state(CdprPlant._fmu_state_from_bytes(blob)) is True


def test_the_decoder_alone_answers_whether_bytes_are_a_state_of_this_slave():
    """Given the slave, _fmu_state_from_bytes checks all that the bytes and its variable table
    tell: the variables (every one, none more, each of its length and type), the entries every
    state holds and the slave's own internal keys. A payload that decodes but does not fit is
    None (fmi2DeSerializeFMUstate: fmi2Error), with every problem logged by name; the slave's
    own state decodes as it was saved."""
    plant = initialized_plant()
    for k in range(3):
        assert plant.do_step(k * 1e-3, 1e-3)
    blob = CdprPlant._fmu_state_to_bytes(plant._get_fmu_state())
    saved = json.loads(blob)

    def misfit(*changes):
        state = copy.deepcopy(saved)
        for change in changes:
            change(state)
        return json.dumps(state).encode()

    misfits = {
        "x with 2 values": misfit(lambda s: s["__vars__"]["x"].pop()),
        "an unknown variable": misfit(lambda s: s["__vars__"].update(no_such=[1.0])),
        "v missing": misfit(lambda s: s["__vars__"].pop("v")),
        "a string in x": misfit(lambda s: s["__vars__"]["x"].__setitem__(0, "1.0")),
        "a fraction in an Integer": misfit(
            lambda s: s["__vars__"]["encoder_counts"].__setitem__(0, 1.5)),
        "internal entry slack missing": misfit(lambda s: s.pop("slack")),
        "an unknown entry": misfit(lambda s: s.update(extra=1)),
        "time not a number": misfit(lambda s: s.update(time="soon")),
        "ready not a boolean": misfit(lambda s: s.update(ready=1)),
        "another slave's state": CdprPid._fmu_state_to_bytes(make(CdprPid)._get_fmu_state()),
    }
    messages(plant)
    for label, data in misfits.items():
        assert CdprPlant._fmu_state_from_bytes(data, plant) is None, label
        logged = messages(plant)
        assert len(logged) == 1 and logged[0][0] == "error", (label, logged)
        assert "fmi2DeSerializeFMUstate refused" in logged[0][1], logged
    both = misfit(lambda s: s["__vars__"]["x"].pop(), lambda s: s.pop("slack"))
    assert CdprPlant._fmu_state_from_bytes(both, plant) is None
    (_, text), = messages(plant)  # every problem, in one message
    assert "variable 'x' has 2 values, not 3" in text and "entry 'slack' is missing" in text, text
    assert CdprPlant._fmu_state_from_bytes(blob, plant) == saved
    assert messages(plant) == []


def test_the_decoder_names_a_huge_number_and_an_empty_array_and_never_raises():
    """Bytes that decode to numbers no float holds, or a slave with a zero-length array
    variable, are answered by name (None and one logged error), never by an exception."""
    plant = initialized_plant()
    saved = json.loads(CdprPlant._fmu_state_to_bytes(plant._get_fmu_state()))
    messages(plant)
    for label, change, problem in [
            ("a huge time", lambda s: s.update(time=10 ** 400), "time = 1000"),
            ("a huge value of x", lambda s: s["__vars__"]["x"].__setitem__(0, 10 ** 400),
             "variable 'x'[0] = 1000")]:
        state = copy.deepcopy(saved)
        change(state)
        assert CdprPlant._fmu_state_from_bytes(json.dumps(state).encode(), plant) is None, label
        (status, text), = messages(plant)
        assert status == "error" and problem in text, (label, text)
    plant.table.arrays["empty"] = []  # a slave whose array variable has no elements
    state = copy.deepcopy(saved)
    state["__vars__"]["empty"] = []
    assert CdprPlant._fmu_state_from_bytes(json.dumps(state).encode(), plant) == state
    assert messages(plant) == []
    state["__vars__"]["empty"] = [1.0]
    assert CdprPlant._fmu_state_from_bytes(json.dumps(state).encode(), plant) is None
    (_, text), = messages(plant)
    assert "variable 'empty' has 1 values, not 0" in text, text


def test_a_state_that_cannot_be_set_nor_undone_is_answered_false_with_both_failures_logged():
    """When the slave cannot restore the state, nor then the state it had (its _restore always
    raises), fmi2SetFMUstate answers False and says both, and the instance refuses to step."""
    plant = initialized_plant()
    assert plant.do_step(0.0, 1e-3)
    state = plant._get_fmu_state()
    messages(plant)

    def cannot(internal):
        raise ValueError("cannot restore")

    plant._restore = cannot
    assert plant._set_fmu_state(state) is False
    (status, text), = messages(plant)
    assert status == "error" and "fmi2SetFMUstate refused" in text, text
    assert "nor the state it had before" in text and "ValueError: cannot restore" in text, text
    assert plant.failure is not None and not plant.do_step(1e-3, 1e-3)


def test_a_state_set_when_the_backup_cannot_be_taken_is_refused_and_changes_nothing():
    """The backup is taken before anything changes: if it cannot be, the state is refused
    (False, logged) and the instance is as it was, not marked failed."""
    plant = initialized_plant()
    assert plant.do_step(0.0, 1e-3)
    state = plant._get_fmu_state()
    assert plant.do_step(1e-3, 1e-3)
    before = CdprPlant._fmu_state_to_bytes(plant._get_fmu_state())
    messages(plant)

    def cannot():
        raise ValueError("no internal state")

    plant._internal = cannot
    assert plant._set_fmu_state(state) is False
    (status, text), = messages(plant)
    assert status == "error" and "no internal state" in text, text
    del plant._internal
    assert plant.failure is None
    assert CdprPlant._fmu_state_to_bytes(plant._get_fmu_state()) == before
