"""The onboard service's configuration and its --check / --dump paths (no flight)."""

import numpy as np
import pytest
import yaml
from pydantic import ValidationError

from onboard.service import (FailsafePolicy, OnboardConfig, autopilot_position_at, link_config,
                             outside_its_contract)
from onboard.vehicle.link import Telemetry
from tests.test_cli import ROOT_EXAMPLE, run


def test_example_config_is_valid_and_dumps_every_default(tmp_path):
    cfg = yaml.safe_load(ROOT_EXAMPLE.read_text())
    OnboardConfig.model_validate(cfg)
    (tmp_path / "keys").mkdir()
    r = run("keys", str(tmp_path / "keys"))
    assert r.returncode == 0
    cfg.update(public_key=str(tmp_path / "keys" / "groundstation.pub"), contracts="published",
               log_path=str(tmp_path / "x.jsonl"))
    path = tmp_path / "onboard.yaml"
    path.write_text(yaml.safe_dump(cfg))
    r = run("onboard", "--config", str(path), "--dump")
    assert r.returncode == 0 and "estimator_timeout_s: 0.5" in r.stdout and "osqp_eps" in r.stdout


def test_the_watchdog_settings_reach_the_autopilot_link(tmp_path):
    default = link_config(OnboardConfig(vehicle="d1", public_key=tmp_path / "gs.pub"))
    assert (default.deadline_s, default.brake_mps2) == (0.2, 3.0)
    tuned = link_config(OnboardConfig(vehicle="d1", public_key=tmp_path / "gs.pub", sysid=3,
                                      failsafe={"watchdog_deadline_s": 0.08, "watchdog_brake_mps2": 5.0}))
    assert (tuned.deadline_s, tuned.brake_mps2, tuned.sysid) == (0.08, 5.0, 3)
    with pytest.raises(ValidationError, match="watchdog_deadline_s"):
        FailsafePolicy(watchdog_deadline_s=0)


def test_bad_configs_name_the_field(tmp_path):
    path = tmp_path / "onboard.yaml"
    path.write_text("vehicle: d1\npublic_key: /nope.pub\ncontroller: rampc\nfailsafe: {plan_loss: panic}\n")
    r = run("onboard", "--config", str(path))
    assert r.returncode == 2 and "failsafe.plan_loss" in r.stderr
    path.write_text("vehicle: d1\npublic_key: /nope.pub\n")
    r = run("onboard", "--config", str(path), "--check")
    assert r.returncode == 2 and "nope.pub" in r.stderr
    r = run("onboard", "--config", str(tmp_path / "missing.yaml"))
    assert r.returncode == 2 and "no such config file" in r.stderr
    path.write_text("vehicle: d1\npublic_key: /nope.pub\ntick_offset_s: 0.05\n")  # a whole period
    r = run("onboard", "--config", str(path))
    assert r.returncode == 2 and "tick_offset_s (0.05) must be below the control period (0.05 s)" in r.stderr
    path.write_text("vehicle: d1\npublic_key: /nope.pub\nopencv_threads: 0\n")
    r = run("onboard", "--config", str(path))
    assert r.returncode == 2 and "opencv_threads" in r.stderr
    path.write_text("vehicle: d1\npublic_key: /nope.pub\nvo_tuning: {window: 15}\n")
    r = run("onboard", "--config", str(path))
    assert r.returncode == 2 and "vo_tuning: unknown VO parameter 'window'" in r.stderr and "window_px" in r.stderr
    path.write_text("vehicle: d1\npublic_key: /nope.pub\nvo_tuning: {window_px: 15.5}\n")
    r = run("onboard", "--config", str(path))
    assert r.returncode == 2 and "VO parameter window_px: expected a whole number, got 15.5" in r.stderr
    path.write_text("vehicle: d1\npublic_key: /nope.pub\ncontroller: mpc\n")  # it flew rampc silently
    r = run("onboard", "--config", str(path))
    assert r.returncode == 2 and "controller must be rampc, sampc, fbl-rmpc or fixed:SETTING, got 'mpc'" in r.stderr
    path.write_text("vehicle: d1\npublic_key: /nope.pub\ncontroller: fbl-rmpc\nattitude: {tilt_max_deg: 95}\n")
    r = run("onboard", "--config", str(path))
    assert r.returncode == 2 and "attitude.tilt_max_deg" in r.stderr, r.stderr


def test_vo_tuning_overrides_only_what_it_names():
    from onboard.estimation.vo import VOConfig

    cfg = VOConfig.with_overrides({"window_px": 15.0, "quality": 0.02})
    assert cfg.window_px == 15 and isinstance(cfg.window_px, int) and cfg.quality == 0.02
    assert cfg.detect_scale == VOConfig().detect_scale
    with pytest.raises(ValueError, match=r"detect_scale \(≥ 1\)"):
        VOConfig.with_overrides({"detect_scale": 0})


def test_check_reports_a_dead_autopilot_link(tmp_path):
    run("keys", str(tmp_path))
    path = tmp_path / "onboard.yaml"
    path.write_text(yaml.safe_dump({"vehicle": "d1", "public_key": str(tmp_path / "groundstation.pub"),
                                    "mavlink_url": "udpin://127.0.0.1:14999"}))
    r = run("onboard", "--config", str(path), "--check", timeout=60)
    assert r.returncode == 2 and "gate 'connected'" in r.stderr


def test_the_contract_table_must_be_the_estimators(tmp_path):
    from onboard.service import contract_table
    from sitl.harness import LIDAR_CONTRACTS

    with pytest.raises(ValueError, match="no published LiDAR contract table"):
        OnboardConfig(vehicle="d1", public_key="/k.pub", estimator="lidar")
    lidar = OnboardConfig(vehicle="d1", public_key="/k.pub", estimator="lidar", contracts=str(LIDAR_CONTRACTS))
    assert [s.setting for s in contract_table(lidar).settings] == ["v1/p3/r20", "v0.75/p3/r20", "v0.5/p3/r20", "v0.3/p2/r20"]
    vo = OnboardConfig(vehicle="d1", public_key="/k.pub", estimator="vo", contracts=str(LIDAR_CONTRACTS))
    with pytest.raises(ValueError, match="a contract table of the lidar estimator, but this service flies vo"):
        contract_table(vo)


def test_a_vehicle_model_sets_the_controllers_axes_and_a_bad_one_is_named(tmp_path):
    from onboard.service import controller_config
    from sitl.harness import SITL_MODEL
    from wire.vehicle_model import read_vehicle_model

    run("keys", str(tmp_path))
    base = {"vehicle": "d1", "public_key": str(tmp_path / "groundstation.pub"), "contracts": "published"}
    cfg = OnboardConfig.model_validate({**base, "model": str(SITL_MODEL)})
    control, model = controller_config(cfg), read_vehicle_model(SITL_MODEL)
    assert control.lag_s == model.per_axis("lag_s") and control.disturbance_accel_mps2 == model.per_axis("w_mps2")
    # fbl-rmpc's law cancels the model's bias: the W it flies with is what the bias leaves
    from sitl.harness import vehicle_model_path

    fbl_model = vehicle_model_path(controller="fbl-rmpc")
    fbl = controller_config(OnboardConfig.model_validate({**base, "model": str(fbl_model), "controller": "fbl-rmpc"}))
    assert fbl.disturbance_accel_mps2 == read_vehicle_model(fbl_model).per_axis("w_compensated_mps2")
    path = tmp_path / "onboard.yaml"
    path.write_text(yaml.safe_dump({**base, "model": str(tmp_path / "none.json")}))
    r = run("onboard", "--config", str(path), "--check")
    assert r.returncode == 2 and "none.json: no such vehicle model" in r.stderr, r.stderr
    (tmp_path / "bad.json").write_text('{"schema": "logicflight.vehicle_model"}')
    path.write_text(yaml.safe_dump({**base, "model": str(tmp_path / "bad.json")}))
    r = run("onboard", "--config", str(path), "--check")
    assert r.returncode == 2 and "bad.json: " in r.stderr and "control_period_s" in r.stderr, r.stderr


def test_the_service_decides_at_the_tick_and_takes_a_dead_time_of_whole_periods(tmp_path):
    """The service's controller models its own timing (the input acts θ after the tick), so a
    control block may give a dead time past the period; another actuation is named."""
    from onboard.control.config import ControllerConfig
    from onboard.service import controller_config

    base = {"vehicle": "d1", "public_key": str(tmp_path / "gs.pub")}
    assert controller_config(OnboardConfig.model_validate(base)).actuation == "at_tick"
    slow = controller_config(OnboardConfig.model_validate({**base, "control": {"dead_time_s": 0.09}}))
    assert slow.actuation == "at_tick" and slow.dead_time_s == (0.09, 0.09, 0.09)
    assert OnboardConfig(**base, control=ControllerConfig(alpha=2.0)).control.actuation == "at_tick"
    with pytest.raises(ValidationError, match="decides at the tick"):
        OnboardConfig.model_validate({**base, "control": {"actuation": "after_estimate"}})
    with pytest.raises(ValidationError, match="when actuation is after_estimate"):
        ControllerConfig(dead_time_s=0.09)


def _service(tmp_path):
    from onboard.service import OnboardService

    return OnboardService(OnboardConfig(vehicle="d1", public_key=tmp_path / "gs.pub", state_dir=tmp_path))


def _plan(version: int, t0: float, shift_m: float = 0.0, from_s: float = 0.0):
    """A 6 s plan along x (tube 0.1 m), moved ``shift_m`` in y from ``from_s`` on."""
    import dataclasses

    from tests.wire.test_messages import make_plan

    plan = make_plan(version=version)
    p = plan.p_m.copy()
    p[plan.t_s >= from_s, 1] += shift_m
    return dataclasses.replace(plan, t0=t0, p_m=p)


def test_a_new_plan_version_is_taken_over_only_where_it_joins_the_flown_one(tmp_path):
    from onboard.reference import Reference

    svc = _service(tmp_path)
    flown = _plan(1, t0=1000.0)
    ref = Reference.from_plan(flown)
    later_change = _plan(2, t0=1000.0, shift_m=0.5, from_s=4.0)  # a replan: the same up to 4 s
    assert svc._take_over(ref, flown, later_change, tick=1002.0) is not None
    jump = _plan(3, t0=1000.0, shift_m=0.5)  # 0.5 m away now, against a 0.1 m tube
    assert svc._take_over(ref, flown, jump, tick=1002.0) is None
    assert "beyond its tube (0.100 m)" in svc.events[-1]
    moved_t0 = _plan(4, t0=1003.0)
    assert svc._take_over(ref, flown, moved_t0, tick=1002.0) is None
    assert "its t0 differs" in svc.events[-1]


def test_a_plan_whose_t0_has_passed_is_refused(tmp_path):
    import asyncio
    import time

    svc = _service(tmp_path)
    svc.cfg.failsafe.plan_wait_s = 0.5
    svc.plan = _plan(1, t0=time.time() - 3.0)
    assert asyncio.run(svc._wait_for_plan()) is None
    assert "its t0 passed 3.0 s ago" in svc.events[-1]
    svc.plan = _plan(2, t0=time.time() + 10.0)
    assert asyncio.run(svc._wait_for_plan()).version == 2


def test_an_estimate_outside_its_contract_is_told_from_the_autopilots_noise():
    # setting's contract 16 mm, the autopilot within 20 mm: 36 mm apart is the most it may be
    assert not outside_its_contract(0.035, 0.016, 0.02)
    assert outside_its_contract(0.037, 0.016, 0.02)
    assert not outside_its_contract(0.4, 0.016, None)  # not configured: only the gate applies
    assert not outside_its_contract(0.4, None, 0.02)  # a setting the table does not know
    assert FailsafePolicy().autopilot_position_error_m is None
    with pytest.raises(ValidationError):
        FailsafePolicy(autopilot_position_error_m=0.0)
    # the autopilot's position, 0.1 s old, carried at 1 m/s east to the period's time
    tel = Telemetry(position_m=np.array([1.0, 2.0, 3.0]), velocity_mps=np.array([1.0, 0.0, 0.0]), stamp=50.0)
    np.testing.assert_allclose(autopilot_position_at(tel, 1000.0, 1000.0, 50.1), [1.1, 2.0, 3.0])
    np.testing.assert_allclose(autopilot_position_at(tel, 999.95, 1000.0, 50.1), [1.05, 2.0, 3.0])
