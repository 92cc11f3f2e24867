"""Tests of the modal high-speed pantograph (001) and its aerodynamic loads."""

import math

import numpy as np
import pytest

from panto_ros.config import config_dir, load_pantograph
from panto_ros.physics.pantograph.aero import TUNNEL_FACTOR, TunnelEntry, UpliftTable
from panto_ros.physics.pantograph.modal import ModalPantograph
from panto_ros.physics.params import ConfigError

TABLE7 = [2.29, 5.10, 8.79, 10.48, 13.41, 17.22, 23.13, 25.51, 29.31, 34.84]


@pytest.fixture(scope='module')
def panto():
    return load_pantograph('hs_modal')


@pytest.fixture(scope='module')
def table():
    return UpliftTable.from_csv(config_dir() / 'data' / 'hs_modal')


def test_builds_from_config(panto):
    assert isinstance(panto, ModalPantograph)
    assert panto.n_state == 20
    assert panto.dof_names[0] == 'mode_1'


def test_wire_spring_out_and_back_gives_table7(panto):
    k = panto.K + 4500.0 * np.outer(panto.phi, panto.phi)
    w2 = np.sort(np.linalg.eigvals(np.linalg.solve(panto.M, k)).real)
    assert np.allclose(np.sqrt(w2) / (2 * math.pi), TABLE7, rtol=1e-9)
    # Alone, only the airbag holds mode 1: 3300 N/m at the head.
    m, _, k_alone = panto.linearise()
    assert panto.linear_mck() is None  # the tunnel history varies in time
    f1 = math.sqrt(k_alone[0, 0] / m[0, 0]) / (2 * math.pi)
    assert k_alone[0, 0] == pytest.approx(3300.0, rel=1e-3)  # m1 rounded to 37.68 kg
    assert f1 == pytest.approx(math.sqrt(k_alone[0, 0] / m[0, 0]) / (2 * math.pi))
    assert f1 == pytest.approx(1.49, abs=0.01)


def test_first_modal_mass_follows_from_the_springs(panto):
    w1 = 2 * math.pi * 2.29
    assert panto.m[0] == pytest.approx((4500 + 3300) / w1 ** 2, rel=2e-4)


def test_uplift_at_table_speeds(table):
    assert table.uplift('whole', 400, 'knuckle-upstream') == pytest.approx(264.73)
    assert table.uplift('head', 600, 'knuckle-upstream') == pytest.approx(345.22)
    assert table.uplift('whole', 400, 'knuckle-downstream') == pytest.approx(-386.01)
    assert table.uplift('head', 400, 'knuckle-downstream') == pytest.approx(212.89)


def test_uplift_interpolation_and_v2_scaling(table):
    u400 = table.uplift('head', 400, 'knuckle-upstream')
    u450 = table.uplift('head', 450, 'knuckle-upstream')
    u425 = table.uplift('head', 425, 'knuckle-upstream')
    assert u400 < u425 < u450
    c = 0.5 * (u400 / 400 ** 2 + u450 / 450 ** 2)
    assert u425 == pytest.approx(c * 425 ** 2)
    # Downstream: only 400 km/h is tabulated, scaled with v^2.
    d = table.uplift('head', 500, 'knuckle-downstream')
    assert d == pytest.approx(212.89 * (500 / 400) ** 2)
    # Below the table: quasi-steady v^2 from the first column.
    assert table.uplift('whole', 200, 'knuckle-upstream') == pytest.approx(264.73 / 4)
    with pytest.raises(ValueError):
        table.uplift('head', 400, 'sideways')


def test_tunnel_history():
    h = TunnelEntry(speed_kmh=400.0)
    low = 1 / TUNNEL_FACTOR
    assert TUNNEL_FACTOR == pytest.approx(12500 / 7200)
    assert h.factor(0.0) == pytest.approx(low)
    assert h.factor(2.0) == pytest.approx(low)
    assert h.rise_s == pytest.approx(25.8 / (400 / 3.6))
    assert h.factor(2.0 + h.rise_s / 2) == pytest.approx(0.5 * (1 + low))
    assert h.factor(2.0 + h.rise_s + 1e-9) == pytest.approx(1.0)
    assert h.factor(h.exit_s) == 1.0
    assert h.factor(h.exit_s + h.rise_s + 0.1) == pytest.approx(low)
    ts = np.linspace(0, h.end_s(), 4001)
    f = np.array([h.factor(t) for t in ts])
    assert np.max(np.abs(np.diff(f))) < 0.01  # continuous
    assert TunnelEntry(400.0, entry_s=-1).factor(3.0) == pytest.approx(low)


def test_static_state_is_equilibrium(panto):
    for zw, k in ((0.0, 4500.0), (0.02, 50_000.0)):
        x = panto.static_state(zw, k)
        z, _ = panto.head(x)
        fc = k * (z - zw)
        assert np.max(np.abs(panto.rhs(0.0, x, fc, 0.0))) < 1e-9


def test_mean_force_share_with_paper_spring(panto):
    # Against the paper's preloaded spring, the static head rise is the modal uplift over
    # the modal stiffness with the wire: z = G / (m w^2).
    x = panto.static_state(-70.0 / 4500.0, 4500.0)
    z, _ = panto.head(x)
    g0 = panto.gen_aero[0] / panto.tunnel.tunnel_factor
    assert z == pytest.approx(g0 / (panto.m[0] * (2 * math.pi * 2.29) ** 2), rel=1e-9)


def test_contact_force_pushes_head_down(panto):
    x = np.zeros(panto.n_state)
    a = panto.rhs(0.0, x, 70.0, 0.0)
    b = panto.rhs(0.0, x, 80.0, 0.0)
    assert (b - a)[10] == pytest.approx(-10.0 / panto.m[0])
    assert np.all((b - a)[11:] == 0)


def test_set_operating_changes_loads(panto):
    p = load_pantograph('hs_modal')
    g400 = p.gen_aero[0]
    p.set_operating(600.0, 'knuckle-downstream')
    assert p.tunnel.speed_kmh == 600.0
    assert p.gen_aero[0] > g400
    p.set_operating(0.0)
    assert p.gen_aero[0] == 0.0


def test_bad_configs_rejected():
    with pytest.raises(ConfigError, match='direction'):
        load_pantograph('hs_modal', {'aero.direction': 'sideways'})
    with pytest.raises(ConfigError, match='modal mass too small'):
        load_pantograph('hs_modal', {'modal_masses.0': 10.0})  # < 4500 / w1^2
    with pytest.raises(ConfigError, match='no table'):
        load_pantograph('hs_modal', {'component_shapes': {'roof': [0.0] * 10}})


def test_open_air_model_is_linear_and_steps_exactly():
    from panto_ros.physics.contact import PenaltyContact
    from panto_ros.physics.integrate import LinearStepper, PantographStepper, make_stepper
    p = load_pantograph('hs_modal', {'aero.tunnel_entry_s': -1.0})
    assert p.linear_mck() is not None
    contact = PenaltyContact(4500.0)
    exact = make_stepper(p, contact, 1e-3)
    assert isinstance(exact, LinearStepper)
    rk = PantographStepper(p, contact, 1e-3, 4)
    x0 = p.static_state(0.0, 4500.0)
    x0[10] = 0.05  # kick mode 1
    xa, xb = x0.copy(), x0.copy()
    for i in range(500):
        zw = 0.01 * np.sin(2 * np.pi * i * 1e-3)
        xa = exact.step(i * 1e-3, xa, zw, 0.0)
        xb = rk.step(i * 1e-3, xb, zw, 0.0)
    assert np.allclose(xa, xb, atol=1e-8)


def test_tunnel_model_uses_runge_kutta():
    from panto_ros.physics.contact import PenaltyContact
    from panto_ros.physics.integrate import LinearStepper, make_stepper
    p = load_pantograph('hs_modal')
    assert not isinstance(make_stepper(p, PenaltyContact(4500.0), 1e-3), LinearStepper)


def test_resistance_table(table):
    assert table.resistance('upper_arm', 400, 'knuckle-upstream') == pytest.approx(-138.72)
    assert table.resistance('upper_arm', 600, 'knuckle-upstream') == pytest.approx(-335.09)
    assert table.resistance('upper_arm', 400, 'knuckle-downstream') == pytest.approx(-136.2)


def test_arm_drag_does_work_with_the_knuckle_sign():
    up = load_pantograph('hs_modal', {'aero.direction': 'knuckle-upstream'})
    down = load_pantograph('hs_modal', {'aero.direction': 'knuckle-downstream'})
    arms = ('upper_arm', 'stabilizer', 'link_arm', 'lower_arm')
    # Knee leading: the arms move aft as the head rises, so the (aft) drag lifts.
    expect_up = sum(-0.1784 * up.uplift_table.resistance(a, 400, 'knuckle-upstream')
                    for a in arms)
    expect_down = sum(+0.1784 * down.uplift_table.resistance(a, 400, 'knuckle-downstream')
                      for a in arms)
    assert up.gen_drag[0] == pytest.approx(expect_up) and expect_up > 0
    assert down.gen_drag[0] == pytest.approx(expect_down) and expect_down < 0
    assert up.gen_aero[0] == pytest.approx(up.gen_uplift[0] + up.gen_drag[0])


def test_config_resolves_the_table_folder(tmp_path, monkeypatch):
    # a user's copy of hs_modal.yaml keeps "tables: data/hs_modal", relative to the
    # config folder (panto_ros.config resolves it; the model takes the path as given)
    import ast
    import shutil

    from panto_ros.physics.pantograph import modal
    copy = tmp_path / 'mine.yaml'
    shutil.copy(config_dir() / 'pantographs' / 'hs_modal.yaml', copy)
    monkeypatch.chdir(tmp_path)
    mine = load_pantograph(str(copy))
    assert mine.uplift_table.components() == load_pantograph('hs_modal').uplift_table \
        .components()
    with pytest.raises(ConfigError, match='aero.tables: cannot read /nowhere'):
        load_pantograph(str(copy), {'aero.tables': '/nowhere'})
    # and the physics module does not reach up into panto_ros.config
    tree = ast.parse(open(modal.__file__, encoding='utf-8').read())
    names = {getattr(n, 'module', None) for n in ast.walk(tree)
             if isinstance(n, ast.ImportFrom)}
    names |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert not any(str(m).startswith('panto_ros.config') for m in names)
