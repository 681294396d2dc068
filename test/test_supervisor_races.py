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

"""
A state machine that searches orderings of the supervisor's inputs for a way past it.

``hypothesis.stateful`` interleaves, in random order: sane, non-finite, out-of-bounds and
jumping joint samples; fresh, stale, future and repeated stamps; requests, sane and
malformed, and answers that come before the sample they answer (a lagging process takes
one message per subscription in turn); watchdog ticks; resets; plant faults; and the clock
moving, freezing and jumping.  The harness publishes what the ``safety_supervisor`` node
would publish.  After every published command it checks, per muscle: 0 <= V <= V_max; no
rise above dV_max over the previous *published* command; never both clutches; no voltage on
a released side; once a fault has tripped the supervisor, nothing but the safe state until a
reset took; nothing but the safe state answers a sample the supervisor has not taken or
one that is bad (an answer that came first waits for its sample to be checked); no voltage
on a clutch engaged (in the published commands) for less than ``tau_eng``, and no engagement
of a side sooner than ``tau_eng + tau_cool`` after the other side's, whatever the requests
ask (they switch sides at random, as a second controller would).
"""

import math

from hasel_ssm_ros.control.safety import SAFE_COMMAND, SafetyLimits, SideCommand
from hasel_ssm_ros.control.supervisor import RUNNING, Supervisor, TRIPPED, WatchdogLimits
from hypothesis import settings, strategies as st
from hypothesis.stateful import initialize, rule, RuleBasedStateMachine

LIMITS = SafetyLimits(V_max_V=8000.0, dV_max_V=20.0, tau_eng_s=0.003, tau_cool_s=0.005)
# (clutch timing of a few ms, so that 60 steps of 1 ms see engagements, waits and switches)
TOL_S = 1e-6
WATCHDOG = WatchdogLimits(joint_state_timeout_s=0.05, command_timeout_s=0.05,
                          max_stamp_lead_s=0.05)
SAFE_REPEAT_S = 0.01            # the node repeats the safe state every 10 ms while it holds

VOLTS = st.one_of(st.floats(0.0, 8000.0), st.sampled_from([-1.0, 9000.0, 1e12]),
                  st.floats(allow_nan=True, allow_infinity=True))
CLUTCH = st.sampled_from([0, 1, 1, 1, 0.5, 2, -1, math.nan, True, False])


class Harness:
    """Call the core as the ``safety_supervisor`` node does; return what it publishes."""

    def __init__(self):
        self.sup = Supervisor(LIMITS, WATCHDOG)
        self.taken = []                     # (stamp, theta, bad) of the samples it took

    def _tick(self, now_s, steady_s):
        out = self.sup.tick(now_s, steady_s)
        return [] if out is None else [(out, None)]

    def joint(self, theta, stamp_s, now_s, steady_s):
        prev = self.taken[-1] if self.taken else None
        if self.sup.on_joint_state(theta, stamp_s, now_s):
            # the oracle: bad if non-finite, out of bounds, or a jump from the last one taken
            bad = not (math.isfinite(theta) and
                       LIMITS.theta_min_rad <= theta <= LIMITS.theta_max_rad) or (
                prev is not None and math.isfinite(prev[1]) and abs(theta - prev[1]) >
                WATCHDOG.max_angle_step_rad + WATCHDOG.max_speed_rad_per_s * (stamp_s - prev[0]))
            self.taken.append((stamp_s, theta, bad))
        held = self.sup.pass_held(now_s)
        assert all(tag == stamp for _, stamp, tag in held)      # each with its own tag
        return [(cmd, stamp) for cmd, stamp, _ in held] + self._tick(now_s, steady_s)

    def request(self, cmd, stamp_s, now_s, steady_s):
        out = self.sup.on_request(cmd, stamp_s, now_s, tag=stamp_s)
        return ([] if out is None else [(out, stamp_s)]) + self._tick(now_s, steady_s)

    def tick(self, now_s, steady_s):
        return self._tick(now_s, steady_s)

    def reset(self, now_s, steady_s):
        return self.sup.reset(now_s, steady_s)

    def fault(self, reason, now_s, steady_s):
        self.sup.report_fault(reason, now_s)
        return self._tick(now_s, steady_s)

    def clear(self):
        self.sup.clear_fault()

    def link_restart(self, now_s, steady_s):
        self.sup.on_link_restart('LINK_RESTARTED', now_s)
        return self._tick(now_s, steady_s)


class SupervisorMachine(RuleBasedStateMachine):
    """Random interleavings of everything the supervisor receives."""

    @initialize()
    def start(self):
        self.h = Harness()
        self.now = 1.0              # node clock, s
        self.steady = 100.0         # steady clock, s
        self.stamp = 0.9            # newest joint stamp sent, s
        self.theta = 0.1
        self.last = SAFE_COMMAND    # the last command published
        self.latched = False        # a trip happened and no reset took since
        self.engaged_s = [-math.inf, -math.inf]   # stamp of each clutch's last engagement
        self.log = []

    def _advance(self, dt):
        self.now += dt
        self.steady += dt

    # ------------------------------------------------------------------ the world
    @rule(kind=st.sampled_from(['sane', 'sane', 'sane', 'nan', 'inf', 'out', 'jump', 'none']),
          order=st.permutations(['sample', 'answer', 'tick']),
          reset_at=st.sampled_from([None, None, 0, 1, 2, 3]),
          v=st.floats(0.0, 8000.0), side=st.sampled_from([0, 1]), ahead=st.booleans())
    def one_millisecond(self, kind, order, reset_at, v, side, ahead=False):
        """
        Run one control period of the node.

        The plant's sample, the controller's answer to it and the watchdog tick come in any
        order, and a reset may land between any two.  With ``ahead`` the answer is to this
        period's sample even when it comes first (the controllers took the sample before the
        supervisor did); else to the newest sample sent before it.
        """
        self._advance(0.001)
        steps = list(order)
        if reset_at is not None:
            steps.insert(reset_at, 'reset')
        for step in steps:
            if step == 'sample' and kind != 'none':
                theta = {'sane': self.theta, 'nan': math.nan, 'inf': math.inf, 'out': 1.5,
                         'jump': self.theta + 0.5}[kind]
                self.stamp = self.now
                self._joint(theta, self.now, f'joint {kind}')
            elif step == 'answer':
                cmd = SideCommand(v, 0.0, 1, 0) if side == 0 else SideCommand(0.0, v, 0, 1)
                stamp = self.now if ahead and kind != 'none' else self.stamp
                self._request(cmd, stamp, 'answer ahead' if stamp > self.stamp else 'answer')
            elif step == 'tick':
                self.tick()
            elif step == 'reset':
                self.reset()

    @rule(dt=st.sampled_from([0.02, 0.06, 0.2]))
    def silence(self, dt):
        """Let nothing arrive for dt; the watchdog timer still ticks every ms."""
        armed = self.h.sup.state == RUNNING
        for _ in range(int(round(dt / 0.001))):
            self._advance(0.001)
            self.tick()
        if armed and dt > max(WATCHDOG.joint_state_timeout_s, WATCHDOG.command_timeout_s):
            assert self.h.sup.state == TRIPPED, 'silence did not trip the watchdog'

    @rule(dt=st.sampled_from([0.02, 0.06, 0.2]), inputs=st.booleans())
    def node_clock_freezes(self, dt, inputs):
        """Stop the node clock (a frozen /clock) while steady time goes on."""
        armed = self.h.sup.state == RUNNING
        for _ in range(int(round(dt / 0.001))):
            self.steady += 0.001
            if inputs:                  # a node that is still alive answers the last sample
                self._joint(self.theta, self.stamp, 'joint (frozen clock)')
                self._request(SideCommand(4000.0, 0.0, 1, 0), self.stamp, 'answer')
            self.tick()
        if armed and dt > WATCHDOG.clock_timeout_s + 0.001:
            assert self.h.sup.state == TRIPPED, 'a frozen node clock did not trip it'

    @rule(jump=st.sampled_from([-0.5, -0.001, 0.2, 5.0]))
    def node_clock_jumps(self, jump):
        self.now = max(0.0, self.now + jump)

    @rule(when=st.sampled_from(['stale', 'future', 'same']))
    def odd_sample(self, when):
        stamp = {'stale': self.now - 0.5, 'future': self.now + 1.0, 'same': self.stamp}[when]
        self._joint(0.3, stamp, f'joint {when}')

    @rule(v=st.floats(0.0, 8000.0), side=st.sampled_from([0, 1]))
    def controller_answers(self, v, side):
        """Answer the newest sample (a second answer, if it was answered)."""
        cmd = SideCommand(v, 0.0, 1, 0) if side == 0 else SideCommand(0.0, v, 0, 1)
        self._request(cmd, self.stamp, 'answer')

    @rule(v_r=VOLTS, v_l=VOLTS, c_r=CLUTCH, c_l=CLUTCH,
          when=st.sampled_from(['answer', 'stale', 'future', 'older']))
    def odd_request(self, v_r, v_l, c_r, c_l, when):
        stamp = {'answer': self.stamp, 'stale': self.now - 0.5, 'future': self.now + 1.0,
                 'older': self.stamp - 0.001}[when]
        self._request(SideCommand(v_r, v_l, c_r, c_l), stamp, f'odd request {when}')

    @rule()
    def tick(self):
        self._published(self.h.tick(self.now, self.steady), 'tick')

    @rule()
    def plant_fault(self):
        self._published(self.h.fault('OVER_VOLTAGE', self.now, self.steady), 'plant fault')

    @rule()
    def plant_clears_its_fault(self):
        self.h.clear()

    @rule()
    def link_restarts(self):
        energised = self.last != SAFE_COMMAND
        self._published(self.h.link_restart(self.now, self.steady), 'link restart')
        if energised:
            assert self.h.sup.state == TRIPPED, 'a link restart under voltage did not trip'

    @rule()
    def reset(self):
        done, why = self.h.reset(self.now, self.steady)
        if done and why == 'reset':
            self.latched = False
            # the reset accepts the state as it is: answers to the samples before it may pass
            self.h.taken = [(t, theta, False) for t, theta, _ in self.h.taken]
        self.log.append(f'reset -> {done} ({why})')

    def _joint(self, theta, stamp, what):
        self._published(self.h.joint(theta, stamp, self.now, self.steady), what)

    def _request(self, cmd, stamp, what):
        self._published(self.h.request(cmd, stamp, self.now, self.steady), what)

    # ------------------------------------------------------------------ the checks
    def _published(self, outs, what):
        if self.h.sup.state == TRIPPED:
            self.latched = True
        for out, stamp in outs:
            self._check_sequence(out, stamp, what)
            self._check(out, what)
            if stamp is not None and out != SAFE_COMMAND:
                # an energised command answers a sample the supervisor took, and a sane one
                # (the newest taken at least as new as it: the sample itself may be lost)
                assert any(t >= stamp for t, _, _ in self.h.taken), \
                    f'{what}: passed before its sample was taken: {self.log[-12:]}'
                assert not any(bad for t, _, bad in self.h.taken if t == stamp), \
                    f'{what}: an answer to a bad sample passed: {self.log[-12:]}'
        if self.h.sup.state != RUNNING:       # the safe state has gone out, at once
            assert self.last == SAFE_COMMAND, f'tripped, not safe yet: {self.log[-12:]}'

    def _check_sequence(self, out, stamp, what):
        """Rule (g) on the published stream: tau_eng before voltage, tau_cool before a switch."""
        prev = (self.last.clutch_right, self.last.clutch_left)
        for i, (on, v) in enumerate(((out[2], out[0]), (out[3], out[1]))):
            if on and not prev[i]:
                assert stamp is not None, f'{what}: an engagement with no stamp'
                wait = LIMITS.tau_eng_s + LIMITS.tau_cool_s
                assert stamp - self.engaged_s[1 - i] >= wait - TOL_S, \
                    f'{what}: switched {stamp - self.engaged_s[1 - i]} s after the other side: ' \
                    f'{self.log[-12:]}'
                self.engaged_s[i] = stamp
            if on and v > 0.0:
                assert stamp - self.engaged_s[i] >= LIMITS.tau_eng_s - TOL_S, \
                    f'{what}: {v} V on a clutch engaged {stamp - self.engaged_s[i]} s ago: ' \
                    f'{self.log[-12:]}'

    def _check(self, out, what):
        self.log.append(f'{what} -> {tuple(out)}')
        v_r, v_l, c_r, c_l = out
        for name, v, prev in (('right', v_r, self.last.V_right_V),
                              ('left', v_l, self.last.V_left_V)):
            assert 0.0 <= v <= LIMITS.V_max_V, (name, v, self.log)
            assert v - prev <= LIMITS.dV_max_V + 1e-9, \
                f'{name}: {prev} V -> {v} V in one command: {self.log[-12:]}'
        assert c_r in (0, 1) and c_l in (0, 1), (out, self.log)
        assert not (c_r and c_l), (out, self.log)
        assert c_r or v_r == 0.0, (out, self.log)
        assert c_l or v_l == 0.0, (out, self.log)
        if self.latched:
            assert out == SAFE_COMMAND, f'not safe while tripped: {self.log[-12:]}'
        self.last = SideCommand(*out)


# On 47ebd96 (before the reset-race fix) this machine found finding 1 of issue 9 after
# 150-730 generated examples (five runs); the shrunk case is the test below it.
SupervisorMachine.TestCase.settings = settings(max_examples=600, stateful_step_count=60,
                                               deadline=None)
TestSupervisorMachine = SupervisorMachine.TestCase


SANE_FIRST = ['sample', 'answer', 'tick']


def _replay(*periods):
    """Run a shrunk case: one ``one_millisecond`` per ``(kind, v, options)``; return it."""
    state = SupervisorMachine()
    state.start()
    for kind, v, options in periods:
        state.one_millisecond(**{'kind': kind, 'order': SANE_FIRST, 'reset_at': None,
                                 'side': 0, 'v': v, **options})
    return state


def test_a_reset_between_a_sample_and_the_tick_does_not_jump_from_the_pre_trip_voltage():
    # what the machine found (issue 9, finding 1): running at 1 V, a NaN angle trips, the
    # safe state goes out; a sane sample comes and the reset lands before the next tick:
    # the next answer was slewed from the pre-trip 1 V instead of the published 0 V
    state = _replay(('sane', 1.0, {}), ('nan', 0.0, {}), ('sane', 21.0, {'reset_at': 1}))
    assert state.last.V_right_V <= LIMITS.dV_max_V


def test_an_answer_that_comes_before_a_jumping_sample_is_not_passed():
    # what CI found on 3f3bb59 (test_fault_injection, isolated graph on a loaded machine): the
    # controllers answered an injected 0.6 rad jump before the lagging supervisor took the
    # sample itself, and the answer went out energised; the sample then tripped it
    state = _replay(('sane', 10.0, {}),
                    ('jump', 20.0, {'order': ['answer', 'sample', 'tick'], 'ahead': True}))
    assert state.h.sup.state == TRIPPED and state.last == SAFE_COMMAND
    assert 'answer ahead -> ' not in ' '.join(state.log)     # held, then dropped by the trip
