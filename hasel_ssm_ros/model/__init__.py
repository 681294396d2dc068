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
Data-driven models (plain Python, no ROS).

``slow_manifold``  the SM map ``s = g(u)`` and its dense inverse
``assm``           the leading-order adiabatic SSM from decaying trajectories
``metrics``        NMTE, the slowness measure rho, RMS and maximum error
``excitation``     random, slowly varying, bounded input signals
``alternatives``   RBF, tanh MLP and RBF-network regressors compared with the polynomial SM
``rate_aware``     the SM with a first-order lag ``s + tau(s) ds/dt = g(u)`` (our extension)
``hysteresis``     the SM behind a Prandtl-Ishlinskii operator, optionally with second-order
                   load dynamics (our extension)
``codec``          every model type from its dict, JSON or ``model`` ROS parameter
"""
