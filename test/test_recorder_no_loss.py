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

"""The recorder loses nothing at 1 kHz, and a SIGINT mid-recording leaves a readable bag."""

from hasel_ssm_ros.bench import recorder
import pytest

# bench_recorder runs the same check for 10 minutes (README); here 20 s, on other domain ids
# than the bench's, so both can run at once.


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_every_message_published_at_1_khz_is_in_the_bag(tmp_path, storage):
    row = recorder.run(str(tmp_path), 20.0, domain_id=94 if storage == 'mcap' else 95,
                       storage=storage)
    assert row['recorder_status'] == 0
    assert row['published'] > 15000                       # about 1 kHz for 20 s
    assert row['in_bag'] == row['published'] == row['in_metadata']
    assert row['lost'] == 0 and row['duplicates'] == 0 and row['gap_free']
    assert (row['first_seq'], row['last_seq']) == (0, row['published'] - 1)


def test_sigint_mid_recording_leaves_a_bag_that_reads_to_its_last_message(tmp_path):
    row = recorder.run(str(tmp_path), 5.0, interrupt_after_s=3.0, domain_id=96)
    assert row['recorder_status'] == 0                    # a clean exit on SIGINT
    assert 0 < row['in_bag'] < row['published']           # it stopped while messages came
    assert row['in_bag'] == row['in_metadata']            # metadata written, and it agrees
    assert row['gap_free'] and row['first_seq'] == 0      # one run up to the last message
