# Copyright 2026 hasel_ssm_ros contributors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""Tests of the trainer core: forced-response bags, ZOH alignment, fit, params files."""

import os

from hasel_ssm_ros import interfaces as itf
from hasel_ssm_ros import training
from hasel_ssm_ros.bench import control
from hasel_ssm_ros.control.pipeline import ControlPipeline
from hasel_ssm_ros.interfaces import JOINT_STATE_TYPE, MUSCLE_COMMAND_TYPE
from hasel_ssm_ros.io import params
from hasel_ssm_ros.io.bags import (BagError, BagWriter, joint_state, muscle_command,
                                   read_topic_series, typestore)
from hasel_ssm_ros.model.excitation import random_excitation
from hasel_ssm_ros.model.slow_manifold import ModelError, NonMonotoneError, SlowManifold
from hasel_ssm_ros.plant.joint import AntagonisticJoint, JointParams
import numpy as np
import pytest
import yaml

T0_NS = 1_765_000_000_000_000_000
"""First joint-state stamp (a realistic epoch time, so int64 stamps matter)."""
PERIOD_NS = 1_000_000
DURATION_S = 40.0
SEED = 3
RIGHT_LEFT = ['elbow_right', 'elbow_left']


def _one_line(excinfo, *parts):
    text = str(excinfo.value)
    assert '\n' not in text, text
    for part in parts:
        assert str(part) in text, (part, text)


def _simulate(duration_s, seed):
    """
    Run the open-loop forced response as record_forced does, keeping the node-level stamps.

    Returns the joint samples ``(stamp, theta)`` (one more than the commands: the initial
    reading) and the commands ``(stamp, V_R, V_L, clutch_R, clutch_L)``, each stamped with the
    sample it was computed from.
    """
    base = control.BASE
    v_max = base.limits.V_max_V
    _, u_cmd = random_excitation(duration_s, control.T_S_S, -v_max, v_max,
                                 control.FORCING_KNOT_SPACING_S, seed=seed, u_start=0.0)
    joint = AntagonisticJoint(JointParams(), seed=seed + 1000)
    pipe = ControlPipeline(base)
    theta = joint.measure()
    samples, commands = [], []
    for k, u in enumerate(u_cmd.tolist()):
        stamp = T0_NS + k * PERIOD_NS
        samples.append((stamp, theta))
        r = pipe.step(0.0, theta, u)
        commands.append((stamp, r.V_right_V, r.V_left_V, r.clutch_right, r.clutch_left))
        theta = joint.step(r.V_right_V, r.V_left_V, r.clutch_right, r.clutch_left)
    samples.append((T0_NS + len(u_cmd) * PERIOD_NS, theta))
    return samples, commands


def _typed(msgtype, stamp_ns, **fields):
    types = typestore().types
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec), frame_id='')
    return types[msgtype](header=header, joint_name='elbow', **fields)


def _write_graph_topics(bag, commands, legacy):
    """Add what the rest of the graph sends for each command: excitation, reference, ..."""
    for topic in itf.LEGACY_TOPICS:
        bag.add_topic('/' + topic, JOINT_STATE_TYPE if legacy else itf.topic_type(topic))
    for stamp, v_r, v_l, _, _ in commands:
        u, t = v_r - v_l, stamp + 300_000
        if legacy:      # the old layout: one name, the values in position / velocity / effort
            msgs = {'excitation': joint_state(stamp, ['elbow'], effort=[u]),
                    'reference': joint_state(stamp, ['elbow'], [0.1]),      # no velocity
                    'feedforward': joint_state(stamp, ['elbow'], [0.1], effort=[u]),
                    'feedback': joint_state(stamp, ['elbow'], [0.05], effort=[0.0])}
        else:
            msgs = {'excitation': _typed(itf.EXCITATION_TYPE, stamp, u_v=u),
                    'reference': _typed(itf.JOINT_REFERENCE_TYPE, stamp, output_unit='rad',
                                        position=0.1, velocity=0.0),
                    'feedforward': _typed(itf.FEEDFORWARD_STATE_TYPE, stamp, output_unit='rad',
                                          theta_d=0.1, theta_d_dot=0.0, v_ff_v=u,
                                          model_type=''),
                    'feedback': _typed(itf.FEEDBACK_STATE_TYPE, stamp, output_unit='rad',
                                       theta_filtered=0.05, error=float('nan'), v_fb_v=0.0)}
        for topic, msg in msgs.items():
            bag.write('/' + topic, t, msg)


def _write(path, samples, commands, storage='mcap', js_names=('elbow',),
           cmd_names=RIGHT_LEFT, legacy=False, graph=False):
    """
    Write joint_states and muscle_command as the plant and supervisor nodes publish them.

    ``legacy``: muscle_command (and with ``graph`` the other topics) as a
    ``sensor_msgs/JointState`` (voltages in effort, clutches in position), the layout of bags
    written before the typed messages.  ``graph``: also the excitation, reference,
    feedforward and feedback a recording of the whole graph holds.
    """
    with BagWriter(path, storage=storage) as bag:
        bag.add_topic('/joint_states', JOINT_STATE_TYPE)
        bag.add_topic('/muscle_command', JOINT_STATE_TYPE if legacy else MUSCLE_COMMAND_TYPE)
        if graph:
            _write_graph_topics(bag, commands, legacy)
        events = [(stamp + 150_000, 0, stamp, theta) for stamp, theta in samples]
        events += [(c[0] + 400_000, 1) + tuple(c) for c in commands]
        for event in sorted(events, key=lambda e: (e[0], e[1])):
            if event[1] == 0:
                _, _, stamp, theta = event
                bag.write('/joint_states', event[0], joint_state(stamp, list(js_names), [theta]))
            else:
                _, _, stamp, v_r, v_l, c_r, c_l = event
                if legacy:
                    msg = joint_state(stamp, list(cmd_names), position=[c_r, c_l],
                                      effort=[v_r, v_l])
                else:
                    msg = muscle_command(stamp, list(cmd_names), (v_r, v_l, c_r, c_l))
                bag.write('/muscle_command', event[0], msg)
    return path


def test_a_bag_of_the_old_joint_state_layout_reads_as_the_typed_one(tmp_path):
    samples, commands = _simulate(0.5, SEED)
    typed = training.load_forced_trajectory(_write(tmp_path / 'typed', samples, commands))
    old = training.load_forced_trajectory(_write(tmp_path / 'old', samples, commands,
                                                 legacy=True))
    for a, b in zip(typed, old):
        np.testing.assert_array_equal(a, b)
    assert typed[0].size > 100 and np.ptp(typed[1]) > 1000.0


def test_a_whole_graph_bag_of_the_old_layout_trains_as_the_typed_one(tmp_path):
    samples, commands = _simulate(6.0, SEED)
    bags = {legacy: _write(tmp_path / str(legacy), samples, commands, legacy=legacy,
                           graph=True) for legacy in (False, True)}
    typed, old = (training.train(bags[legacy], order=3, holdout_fraction=0.25)
                  for legacy in (False, True))
    assert typed.model.coefficients.tolist() == old.model.coefficients.tolist()
    assert typed.nmte_holdout == old.nmte_holdout and typed.u_range == old.u_range
    # the other topics read alike in both layouts (the excitation is the u trained on)
    u = [c[1] - c[2] for c in commands]
    for legacy, path in bags.items():
        exc = read_topic_series(path, itf.TOPIC_EXCITATION)
        assert exc.msgtype == (JOINT_STATE_TYPE if legacy else itf.EXCITATION_TYPE)
        assert exc.fields['u_v'].tolist() == u
        ref = read_topic_series(path, itf.TOPIC_REFERENCE)
        assert set(ref.fields['velocity'].tolist()) == {0.0}      # a set point: rate 0


@pytest.fixture(scope='module')
def forced(tmp_path_factory):
    samples, commands = _simulate(DURATION_S, SEED)
    path = _write(tmp_path_factory.mktemp('forced') / 'bag', samples, commands)
    return path, samples, commands


def test_forced_bag_aligns_to_what_record_forced_records(forced):
    path, samples, commands = forced
    t_s, u, theta = training.load_forced_trajectory(path)
    u_ref, theta_ref = control.record_forced(JointParams(), DURATION_S, seed=SEED)
    assert u.size == theta.size == t_s.size == len(commands) == u_ref.size
    np.testing.assert_array_equal(u, u_ref)
    np.testing.assert_array_equal(theta, theta_ref)
    np.testing.assert_allclose(t_s, 1e-3 * np.arange(u.size), rtol=0, atol=1e-12)


def test_train_on_forced_bag_matches_the_direct_fit_and_generalises(forced):
    path, _, _ = forced
    result = training.train(path, order=7)
    _, u, theta = training.load_forced_trajectory(path)
    n_hold = int(round(0.25 * u.size))
    assert (result.n_train, result.n_holdout) == (u.size - n_hold, n_hold)
    # the calibrated range is what the training part excited, within the declared +-V_max
    span = (float(u[:result.n_train].min()), float(u[:result.n_train].max()))
    assert result.u_range == span and result.source == str(path)
    assert -8000.0 <= span[0] < -5000.0 and 5000.0 < span[1] <= 8000.0
    assert result.declared_range == (-8000.0, 8000.0) and result.cv_nmte_by_order == {}
    assert (result.model.u_min, result.model.u_max) == span
    assert result.model.order == 7 and result.model.increasing
    assert (result.model.input_unit, result.model.output_unit) == ('V', 'rad')
    assert 0.0 < result.nmte_holdout < 0.12
    direct = SlowManifold.fit([(u[:result.n_train], theta[:result.n_train])], order=7,
                              monotone=True, input_unit='V', output_unit='rad', u_range=span)
    grid = np.linspace(*span, 101)
    np.testing.assert_allclose(result.model.predict(grid), direct.predict(grid), rtol=0,
                               atol=1e-12)
    np.testing.assert_allclose(result.model.coefficients, direct.coefficients, rtol=1e-12)


def test_zero_order_hold_alignment_on_a_tiny_bag(tmp_path):
    ms = 1_000_000
    samples = [(10 * ms, 0.0), (20 * ms, 0.1), (30 * ms, 0.2), (40 * ms, 0.3), (50 * ms, 0.4)]
    # (stamp, V_R, V_L, clutch_R, clutch_L): u = V_R - V_L = 100, -250, 300
    commands = [(15 * ms, 100.0, 0.0, 1, 0), (30 * ms, 0.0, 250.0, 0, 1),
                (31 * ms, 500.0, 200.0, 1, 0)]
    for storage in ('mcap', 'sqlite3'):
        path = _write(tmp_path / storage, samples, commands, storage=storage)
        t_s, u, theta = training.load_forced_trajectory(path)
        # 10 ms: before the first command, dropped; 20 ms: the 15 ms command; 30 ms: the
        # command stamped 30 ms acts after this sample, so still the 15 ms one; 40 and 50 ms:
        # the last command before them (31 ms).
        np.testing.assert_array_equal(u, [100.0, 100.0, 300.0, 300.0])
        np.testing.assert_array_equal(theta, [0.1, 0.2, 0.3, 0.4])
        np.testing.assert_allclose(t_s, [0.0, 0.01, 0.02, 0.03], rtol=0, atol=1e-15)


def _ramp_bag(path, n, u_of_k, theta_of_u=lambda u: 1e-4 * u, js_stamps=None,
              js_names=('elbow',), cmd_names=RIGHT_LEFT):
    """Bag with n samples; command k (stamped like sample k) applies u_of_k(k)."""
    stamps = js_stamps if js_stamps is not None else [T0_NS + k * PERIOD_NS for k in range(n)]
    u = [float(u_of_k(k)) for k in range(n)]
    samples = [(stamps[0], 0.0)] + [(stamps[k], theta_of_u(u[k - 1])) for k in range(1, n)]
    commands = [(stamps[k], max(u[k], 0.0), max(-u[k], 0.0), int(u[k] > 0), int(u[k] < 0))
                for k in range(n)]
    return _write(path, samples, commands, js_names=js_names, cmd_names=cmd_names)


def test_wrong_joint_name_is_refused(tmp_path, forced):
    path, _, _ = forced
    with pytest.raises(BagError) as exc:
        training.train(path, joint_name='knee')
    _one_line(exc, "['knee_right', 'knee_left']", "['elbow_right', 'elbow_left']")
    bag = _ramp_bag(tmp_path / 'bag', 50, lambda k: 100.0 * k, js_names=('shoulder',))
    with pytest.raises(BagError) as exc:
        training.load_forced_trajectory(bag)
    _one_line(exc, "'shoulder'", "'elbow'", '/joint_states')


def test_wrong_muscle_names_are_refused(tmp_path):
    bag = _ramp_bag(tmp_path / 'bag', 50, lambda k: 100.0 * k,
                    cmd_names=['elbow_left', 'elbow_right'])
    with pytest.raises(BagError) as exc:
        training.load_forced_trajectory(bag)
    _one_line(exc, '/muscle_command', "['elbow_left', 'elbow_right']",
              "['elbow_right', 'elbow_left']")


def test_too_few_samples_are_refused(tmp_path):
    bag = _ramp_bag(tmp_path / 'bag', 150, lambda k: -8000.0 + 107.0 * k)
    with pytest.raises(BagError) as exc:
        training.train(bag, order=7)
    _one_line(exc, 'at least 160')
    result = training.train(bag, order=3)           # 20 * 4 = 80 training samples suffice
    assert result.n_train >= 80 and result.model.order == 3


def test_too_little_input_range_is_refused(tmp_path):
    constant = _ramp_bag(tmp_path / 'constant', 400, lambda k: 2000.0)
    with pytest.raises(BagError) as exc:
        training.train(constant, order=7)
    _one_line(exc, '1 distinct levels', 'order 7')
    with pytest.raises(BagError) as exc:
        training.train(constant)                    # 'auto' needs two levels at least
    _one_line(exc, '1 distinct levels', 'order 1')
    narrow = _ramp_bag(tmp_path / 'narrow', 400, lambda k: 2000.0 + 0.5 * k)  # 200 V span
    with pytest.raises(BagError) as exc:
        training.train(narrow)
    _one_line(exc, '5 % of the declared range [-8000, 8000] V')
    assert training.train(narrow, u_range=(1900.0, 2300.0), order=2).model.order == 2


def test_non_increasing_joint_state_stamps_are_refused(tmp_path):
    stamps = [T0_NS + k * PERIOD_NS for k in range(50)]
    stamps[17] = stamps[16]
    bag = _ramp_bag(tmp_path / 'bag', 50, lambda k: 100.0 * k, js_stamps=stamps)
    with pytest.raises(BagError) as exc:
        training.load_forced_trajectory(bag)
    _one_line(exc, '/joint_states', 'message 17')


def test_no_overlap_in_time_is_refused(tmp_path):
    samples = [(T0_NS + k * PERIOD_NS, 0.0) for k in range(10)]
    late = T0_NS + 100 * PERIOD_NS
    commands = [(late + k * PERIOD_NS, 100.0, 0.0, 1, 0) for k in range(10)]
    bag = _write(tmp_path / 'bag', samples, commands)
    with pytest.raises(BagError) as exc:
        training.load_forced_trajectory(bag)
    _one_line(exc, 'do not overlap')


def test_a_fit_that_is_not_monotone_is_refused(tmp_path):
    bag = _ramp_bag(tmp_path / 'bag', 800, lambda k: -8000.0 + 20.0 * k,
                    theta_of_u=lambda u: (u / 8000.0) ** 2)
    with pytest.raises(NonMonotoneError) as exc:
        training.train(bag, monotone=False)
    _one_line(exc, 'not monotone')


def test_bad_arguments_are_refused(forced):
    path, _, _ = forced
    for kwargs in ({'order': 0}, {'order': 'seven'}, {'order': 16}, {'order': True},
                   {'holdout_fraction': 0.0}, {'holdout_fraction': 1.0},
                   {'u_range': (1.0, -1.0)}, {'V_max_V': -5.0},
                   {'muscles': 'single', 'output_unit': 'mm'},
                   {'output_unit': 'm'}):
        with pytest.raises(ModelError):
            training.train(path, **kwargs)


# ---------------------------------------------------------------------------- one muscle
def _lagged(u, g, tau_s, dt_s):
    """First-order lag ``tau s' = g(u) - s`` of a static map (a slow, one-sided muscle)."""
    s = np.zeros_like(u)
    a = dt_s / tau_s
    for k in range(1, u.size):
        s[k] = s[k - 1] + a * (g(u[k]) - s[k - 1])
    return s


def _hasel_map(v):
    """Return a Peano-HASEL-like static stroke in m (zips from 1 kV, about 5.3 mm at 8 kV)."""
    return 5.3e-3 * np.tanh(np.clip(v - 1000.0, 0.0, None) / 1500.0)


def _single_bag(path, u, s, period_ns=10_000_000, name='hasel', antagonistic=False):
    """Write a forced-response bag of one muscle (or of the joint, u signed)."""
    from hasel_ssm_ros import interfaces as itf
    names = itf.muscle_names(name, itf.ANTAGONISTIC if antagonistic else itf.SINGLE)
    with BagWriter(path) as bag:
        bag.add_topic('/joint_states', JOINT_STATE_TYPE)
        bag.add_topic('/muscle_command', MUSCLE_COMMAND_TYPE)
        for k in range(u.size):
            stamp = T0_NS + k * period_ns
            bag.write('/joint_states', stamp, joint_state(stamp, [name], [s[k]]))
            v = float(u[k])
            command = (max(v, 0.0), max(-v, 0.0), int(v > 0), int(v < 0))
            bag.write('/muscle_command', stamp + 1, muscle_command(stamp, names, command))
    return path


@pytest.fixture(scope='module')
def one_muscle(tmp_path_factory):
    """100 Hz, 200 s of a slow random 0..8 kV forcing of one muscle (the bench case)."""
    _, u = random_excitation(200.0, 0.01, 0.0, 8000.0, 2.0, seed=5, u_start=0.0)
    s = _lagged(u, _hasel_map, 0.1, 0.01)
    s = s + 5e-6 * np.random.default_rng(5).standard_normal(u.size)
    return _single_bag(tmp_path_factory.mktemp('one') / 'bag', u, s), u, s


def test_a_single_muscle_bag_trains_a_one_sided_model_whose_inverse_stays_in_the_data(
        one_muscle):
    bag, u, _ = one_muscle
    with pytest.raises(BagError) as exc:            # the antagonistic layout is the default
        training.train(bag, joint_name='hasel')
    _one_line(exc, "names are ['hasel']", 'set muscles: single')
    result = training.train(bag, joint_name='hasel', muscles='single')
    model = result.model
    assert (model.input_unit, model.output_unit) == ('V', 'm')
    assert result.declared_range == (0.0, 8000.0)
    n = result.n_train
    assert (model.u_min, model.u_max) == (float(u[:n].min()), float(u[:n].max()))
    assert 0.0 <= model.u_min < 100.0 and model.u_max > 7000.0
    # the inverse of the lowest stroke (and of anything below it) is the range's low end
    low = float(model.predict(model.u_min))
    for target in (low - 1e-3, low):
        assert model.inverse(target) == pytest.approx(model.u_min)
    assert model.u_min <= model.inverse(0.0) < 1500.0     # no negative voltage for 0 mm
    grid = np.linspace(-2e-3, 8e-3, 201)
    v = model.inverse(grid)
    assert np.all(v >= model.u_min) and np.all(v <= model.u_max) and np.all(np.diff(v) >= 0)
    # the order is the cross-validated one, each order's CV error is reported
    assert set(result.cv_nmte_by_order) == set(range(1, 8))
    best = min(result.cv_nmte_by_order.values())
    assert model.order == min(k for k, e in result.cv_nmte_by_order.items()
                              if e <= 1.005 * best)
    assert model.order >= 3 and result.nmte_holdout < 0.06


def test_data_beyond_the_declared_range_are_refused_in_one_line(one_muscle):
    bag, u, _ = one_muscle
    with pytest.raises(BagError) as exc:
        training.train(bag, joint_name='hasel', muscles='single', V_max_V=4000.0)
    _one_line(exc, f'{u.max():.6g}', 'beyond the declared range [0, 4000] V')
    with pytest.raises(BagError) as exc:
        training.train(bag, joint_name='hasel', muscles='single', V_min_V=1000.0)
    _one_line(exc, 'beyond the declared range [1000, 8000] V')


def test_the_cross_validation_picks_a_low_order_for_a_linear_map(tmp_path):
    _, u = random_excitation(100.0, 0.01, 0.0, 6000.0, 1.0, seed=8, u_start=0.0)
    s = 1e-6 * u + 2e-6 * np.random.default_rng(8).standard_normal(u.size)
    result = training.train(_single_bag(tmp_path / 'bag', u, s), joint_name='hasel',
                            muscles='single', order='auto')
    assert result.model.order == 1, result.cv_nmte_by_order


def _chirp(top_V, tau_s):
    """Return a chirp over [0, top_V] (0.02 to 2 Hz in 60 s) and its lagged HASEL stroke."""
    t = np.arange(0.0, 60.0, 0.01)
    u = 0.5 * top_V * (1.0 + np.sin(2.0 * np.pi * np.cumsum(0.02 + 2.0 * t / 60.0) * 0.01))
    return u, _lagged(u, _hasel_map, tau_s, 0.01)


def test_a_fold_back_fit_on_a_chirp_that_excites_part_of_the_range_is_refused(tmp_path):
    # A chirp over 0..5 kV of the joint's +-8 kV: the order-7 least-squares fit rises over
    # the data and climbs to tens of metres at -8 kV.  Measured against that extrapolated
    # image the fold inside the data looked like 0.02 %, and the fit was taken as a
    # *decreasing* map (inverse(1 mm) > inverse(3 mm)): the span and the direction are
    # now those of the excited inputs, so it is refused.
    u, s = _chirp(5000.0, 0.2)
    with pytest.raises(NonMonotoneError) as exc:
        SlowManifold.fit([(u, s)], order=7, monotone=False, u_range=(-8000.0, 8000.0))
    _one_line(exc, 'not monotone on [-8000, 8000] V')
    # the trainer calibrates on what was excited: there the same fit is monotone
    bag = _single_bag(tmp_path / 'joint', u, s, name='elbow', antagonistic=True)
    result = training.train(bag, order=7, monotone=False, holdout_fraction=0.1)
    model = result.model
    assert 0.0 <= model.u_min and model.u_max <= 5000.0
    assert model.inverse(1e-3) < model.inverse(3e-3)
    # a chirp fast enough for the fit to fold inside the data is refused there too
    u, s = _chirp(5000.0, 0.02)
    bag = _single_bag(tmp_path / 'fast', u, s, name='elbow', antagonistic=True)
    with pytest.raises(NonMonotoneError) as exc:
        training.train(bag, order=7, monotone=False, holdout_fraction=0.1)
    _one_line(exc, 'not monotone on [', 'Fit with monotone=True')
    assert training.train(bag, order=7, monotone=True, holdout_fraction=0.1).model.increasing


# ---------------------------------------------------------------------------- params files
@pytest.fixture
def model():
    return SlowManifold([0.1 / 3, 1.1e-4, 3.3e-9, 1.7e-13 / 7, 2.5e-18], -8000.0, 8000.0,
                        input_unit='V', output_unit='rad', n_grid=2049)


def test_params_yaml_round_trip_is_exact(tmp_path, model):
    path = tmp_path / 'feedforward.yaml'
    assert params.write_params_yaml(path, 'feedforward', model,
                                    extra={'joint_name': 'elbow'}) == path
    doc = yaml.safe_load(path.read_text())
    written = doc['feedforward']['ros__parameters']
    assert set(written) == {'model', 'joint_name'}          # the model is ONE parameter
    assert written['model'] == model.to_json()              # the model's own codec, exactly
    assert written['joint_name'] == 'elbow'
    back = params.read_params_yaml(path, 'feedforward')
    assert back.to_dict() == model.to_dict()
    np.testing.assert_array_equal(back.coefficients, model.coefficients)
    assert os.listdir(tmp_path) == ['feedforward.yaml']             # no temporary left


def test_a_failing_write_leaves_no_file(tmp_path, model, monkeypatch):
    path = tmp_path / 'feedforward.yaml'
    with pytest.raises(ModelError) as exc:                            # cannot be serialised
        params.write_params_yaml(path, 'feedforward', model, extra={'bad': object()})
    _one_line(exc, "'bad'")
    assert os.listdir(tmp_path) == []

    def refuse(src, dst):
        raise OSError('disk full')

    monkeypatch.setattr(params.os, 'replace', refuse)
    with pytest.raises(OSError):
        params.write_params_yaml(path, 'feedforward', model)
    assert os.listdir(tmp_path) == []
    monkeypatch.undo()
    params.write_params_yaml(path, 'feedforward', model)
    before = path.read_bytes()
    monkeypatch.setattr(params.os, 'replace', refuse)
    other = SlowManifold([0.0, 2e-4], -8000.0, 8000.0, input_unit='V', output_unit='rad')
    with pytest.raises(OSError):
        params.write_params_yaml(path, 'feedforward', other)
    assert path.read_bytes() == before and os.listdir(tmp_path) == ['feedforward.yaml']


def test_read_params_yaml_refuses_malformed_files(tmp_path, model):
    path = tmp_path / 'p.yaml'
    params.write_params_yaml(path, 'feedforward', model)
    with pytest.raises(ModelError) as exc:
        params.read_params_yaml(path, 'trainer')
    _one_line(exc, "'trainer'", 'feedforward')
    with pytest.raises(ModelError) as exc:
        params.read_params_yaml(tmp_path / 'missing.yaml', 'feedforward')
    _one_line(exc, 'missing.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('feedforward: {ros__parameters: [\n')
    with pytest.raises(ModelError) as exc:
        params.read_params_yaml(bad, 'feedforward')
    _one_line(exc, 'bad.yaml')
    bad.write_text(yaml.safe_dump({'feedforward': {'ros__parameters': {      # no model.* form
        'model.coefficients': [0.0, 1e-4], 'model.u_min': -1.0, 'model.u_max': 1.0}}}))
    with pytest.raises(ModelError) as exc:
        params.read_params_yaml(bad, 'feedforward')
    _one_line(exc, 'bad.yaml', "no 'model' string parameter")
    bad.write_text(yaml.safe_dump({'feedforward': {'ros__parameters': {'joint_name': 'x'}}}))
    with pytest.raises(ModelError) as exc:
        params.read_params_yaml(bad, 'feedforward')
    _one_line(exc, "no 'model' string parameter")
    bad.write_text(yaml.safe_dump({'feedforward': {'ros__parameters': {'model': '{oops'}}}))
    with pytest.raises(ModelError) as exc:
        params.read_params_yaml(bad, 'feedforward')
    _one_line(exc, 'not valid JSON')
    nested = tmp_path / 'nested.yaml'                                      # nor a nested dict
    nested.write_text(yaml.safe_dump({'feedforward': {'ros__parameters': {
        'model': model.to_dict()}}}))
    with pytest.raises(ModelError) as exc:
        params.read_params_yaml(nested, 'feedforward')
    _one_line(exc, 'nested.yaml', 'found dict')


def test_read_params_yaml_finds_a_node_under_a_namespace_and_refuses_two(tmp_path, model):
    for key in ('/**/feedforward', '/elbow/feedforward', 'feedforward'):
        path = tmp_path / 'p.yaml'
        params.write_params_yaml(path, key, model)
        assert params.read_params_yaml(path, 'feedforward').to_dict() == model.to_dict()
        assert params.read_params_yaml(path, key).to_dict() == model.to_dict()
    with pytest.raises(ModelError) as exc:          # a key under a namespace is not a prefix
        params.read_params_yaml(path, '/elbow/feedforward')
    _one_line(exc, "no node '/elbow/feedforward'")
    both = tmp_path / 'both.yaml'
    section = {'ros__parameters': {'model': model.to_json()}}
    both.write_text(yaml.safe_dump({'/elbow/feedforward': section,
                                    '/wrist/feedforward': section}))
    with pytest.raises(ModelError) as exc:
        params.read_params_yaml(both, 'feedforward')
    _one_line(exc, 'ambiguous', '/elbow/feedforward, /wrist/feedforward')
    assert params.read_params_yaml(both, '/wrist/feedforward').to_dict() == model.to_dict()


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_train_on_a_bag_written_by_rosbags_writer_directly(tmp_path, forced, storage):
    """Another tool's bag (rosbags' own Writer, metadata version 8, namespaced topics)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores

    _, samples, commands = forced
    store = get_typestore(Stores.ROS2_JAZZY)
    js, hdr, tm = (store.types[t] for t in (JOINT_STATE_TYPE, 'std_msgs/msg/Header',
                                            'builtin_interfaces/msg/Time'))

    def msg(stamp, names, position, effort=()):
        return js(header=hdr(stamp=tm(sec=stamp // 10 ** 9, nanosec=stamp % 10 ** 9),
                             frame_id=''), name=list(names),
                  position=np.array(position, dtype=float), velocity=np.array([], dtype=float),
                  effort=np.array(effort, dtype=float))

    path = tmp_path / 'foreign'
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=8, storage_plugin=plugin) as writer:
        c_js = writer.add_connection('/arm/joint_states', JOINT_STATE_TYPE, typestore=store)
        c_cmd = writer.add_connection('/arm/muscle_command', JOINT_STATE_TYPE, typestore=store)
        for stamp, theta in samples:
            writer.write(c_js, stamp + 100_000, store.serialize_cdr(
                msg(stamp, ['elbow'], [theta]), JOINT_STATE_TYPE))
        for cstamp, v_r, v_l, c_r, c_l in commands:
            writer.write(c_cmd, cstamp + 300_000, store.serialize_cdr(
                msg(cstamp, RIGHT_LEFT, [c_r, c_l], [v_r, v_l]), JOINT_STATE_TYPE))
    result = training.train(path, input_topic='/arm/muscle_command',
                            output_topic='/arm/joint_states')
    ours = training.train(forced[0])
    grid = np.linspace(-8000.0, 8000.0, 51)
    np.testing.assert_allclose(result.model.predict(grid), ours.model.predict(grid), rtol=0,
                               atol=1e-9)
    assert result.nmte_holdout == pytest.approx(ours.nmte_holdout, rel=1e-6)


def test_rate_aware_training_reports_both_nmtes_and_round_trips_its_params_file(
        forced, tmp_path):
    path, _, _ = forced
    res = training.train(path, model_type='rate_aware')
    assert res.model_type == res.requested_model_type == 'rate_aware' and res.note == ''
    assert res.model.to_dict()['model_type'] == 'rate_aware_first_order_lag'
    assert set(res.nmte_by_model) == {'slow_manifold', 'rate_aware'}
    assert res.nmte_holdout == res.nmte_by_model['rate_aware']
    assert res.model.tau_coefficients[0] > 0.0        # the joint lags behind g(u)
    static = training.train(path)
    assert static.model_type == 'slow_manifold'
    assert static.nmte_holdout == pytest.approx(res.nmte_by_model['slow_manifold'])
    out = tmp_path / 'ff.yaml'
    params.write_params_yaml(out, 'feedforward', res.model)
    assert params.read_params_yaml(out, 'feedforward').to_dict() == res.model.to_dict()


def test_rate_aware_training_keeps_the_static_sm_when_the_lag_does_not_beat_it(tmp_path):
    """A joint without a lag: the rate-aware fit cannot beat the SM held out, so the SM stays."""
    _, commands = _simulate(DURATION_S, SEED)
    rng = np.random.default_rng(SEED)
    u = np.array([0.0] + [c[1] - c[2] for c in commands])
    theta = 0.5 * np.tanh(u / 4000.0) + 1e-3 * rng.standard_normal(u.size)   # static: no lag
    samples = [(T0_NS + k * PERIOD_NS, float(th)) for k, th in enumerate(theta)]
    bag = _write(tmp_path / 'static', samples, commands)
    res = training.train(bag, model_type='rate_aware')
    assert res.requested_model_type == 'rate_aware'
    assert res.model_type == 'slow_manifold'
    assert isinstance(res.model, SlowManifold)
    assert res.nmte_by_model['rate_aware'] >= (
        1.0 - training.MIN_DYNAMIC_GAIN) * res.nmte_by_model['slow_manifold']
    assert res.nmte_holdout == res.nmte_by_model['slow_manifold']
    assert '\n' not in res.note and 'kept the static SM' in res.note, res.note
    assert training.train(bag).note == ''   # nothing to say when the SM was asked for


def test_rate_aware_training_refuses_a_bad_model_type_and_a_gap_in_the_samples(tmp_path):
    with pytest.raises(ModelError) as exc:
        training.train(tmp_path / 'none', model_type='lag')
    _one_line(exc, 'model_type', 'lag')
    samples, commands = _simulate(8.0, SEED)
    del samples[3000:3010]                           # 10 ms of joint states lost
    bag = _write(tmp_path / 'gap', samples, commands)
    with pytest.raises(BagError) as exc:
        training.train(bag, model_type='rate_aware', order=3)
    _one_line(exc, 'gap', 'uniformly sampled')
    assert training.train(bag, order=3).model_type == 'slow_manifold'
