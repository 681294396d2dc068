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
hasel_ssm_ros: slow-manifold modelling and control of HASEL artificial muscles.

Layers (each imports only from the ones below it)::

    bench/       offline benchmarks (console scripts, ``python -m hasel_ssm_ros.bench.<name>``)
    plant/       analytic plants: SDOF oscillator, N-pouch HASEL actuator
    model/       slow manifold (SM), adiabatic SSM (aSSM), metrics (NMTE, rho), excitation

Nothing outside a future ``nodes/`` layer imports rclpy.
"""

__version__ = '0.1.0'
