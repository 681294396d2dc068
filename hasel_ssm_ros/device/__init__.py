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
The link to the joint's DAQ (plain Python, no ROS).

``protocol``     the UDP datagrams (encode / decode, checks, MACs; spec in ``doc/protocol.md``)
``session``      the sessions and replay windows of both ends (no sockets)
``guard``        the device's own limits on what it drives
``keys``         the link key in a file (``hardware_bridge``'s ``device_key_file``)
``client``       the host end: :class:`~hasel_ssm_ros.device.client.BridgeClient`
``fake_device``  a simulated DAQ running the joint plant, for tests and the bench
"""
