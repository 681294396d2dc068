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
Controller core of the antagonistic HASEL joint (plain Python, no ROS).

``ema``        EMA of the measured angle, ``theta~_k = alpha theta_k + (1-alpha) theta~_{k-1}``
``pi``         PI feedback ``V_fb``, trapezoidal integral, conditional-integration anti-windup
``scheduler``  antagonistic clutch state machine (``tau_eng``, ``tau_ramp``, ``tau_cool``)
``safety``     terminal safety stage: saturation, slew, digital outputs, joint-angle bounds
``pipeline``   one controller sample: EMA, ``V_ff = g^{-1}(theta_d)``, PI, scheduler, safety
"""

from hasel_ssm_ros.control.ema import EmaFilter
from hasel_ssm_ros.control.pi import PiController
from hasel_ssm_ros.control.pipeline import ControllerConfig, ControlPipeline, MODES, StepResult
from hasel_ssm_ros.control.safety import (SAFE_COMMAND, SafetyLimits, SafetyResult, SafetyStage,
                                          SideCommand)
from hasel_ssm_ros.control.scheduler import (ClutchScheduler, Phase, SchedulerOutput,
                                             SchedulerParams)

__all__ = [
    'ClutchScheduler', 'ControlPipeline', 'ControllerConfig', 'EmaFilter', 'MODES', 'Phase',
    'PiController', 'SAFE_COMMAND', 'SafetyLimits', 'SafetyResult', 'SafetyStage',
    'SchedulerOutput', 'SchedulerParams', 'SideCommand', 'StepResult',
]
