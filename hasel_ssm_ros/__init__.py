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

Layers, lowest first; a module imports only from its own layer and the ones below
(``test/test_layering.py`` checks it, and that nothing below ``nodes`` imports rclpy)::

    limits                     the limits every node must agree on (V_max, dV_max, T_s, ...)
    interfaces, model, plant   topic names and message layouts; SM, aSSM, NMTE, rho;
                               the analytic plants (SDOF, HASEL, antagonistic joint)
    io, control, device        bags and files; controllers, scheduler, safety; the DAQ link
    training                   the trainer's core (bag -> fitted SM, held-out NMTE)
    nodes                      the ROS 2 nodes (thin adapters around the core), the NODES
                               registry, params_doc (doc/parameters.md from the nodes)
    bringup                    the whole graph, composed or as processes
    bench                      offline and graph benchmarks (console scripts)
"""

__version__ = '0.1.0'
