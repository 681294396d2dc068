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

"""ModelLoader: models built in a worker thread, swapped into a FeedforwardStage, latest wins."""

import threading

from hasel_ssm_ros.control.stages import FeedforwardStage, ModelLoader
from hasel_ssm_ros.model.slow_manifold import MAX_N_GRID, SlowManifold


def _model(slope, n_grid=257):
    return SlowManifold([0.0, slope], -8000.0, 8000.0, input_unit='V', output_unit='rad',
                        n_grid=n_grid, build=False)


class _Slow:
    """A model whose table build waits for a go signal."""

    def __init__(self, model):
        self.model, self.go, self.started = model, threading.Event(), threading.Event()
        self.input_unit, self.output_unit, self.inverse = 'V', 'rad', model.inverse

    def build_inverse(self, pause_s=0.0):
        self.started.set()
        assert self.go.wait(10.0)
        self.model.build_inverse(pause_s)


def test_a_submitted_model_comes_in_force_built_and_is_reported():
    stage = FeedforwardStage(None, 8000.0)
    swaps = []
    loader = ModelLoader(stage, lambda m, d: swaps.append((m, d)))
    model = _model(1e-4, MAX_N_GRID)
    loader.submit(model)
    assert loader.wait_idle(10.0)
    assert stage.model is model and model.inverse_built and swaps[0][0] is model
    assert 0.0 < swaps[0][1] < 10.0 and abs(stage.compute(0.3) - 3000.0) < 1e-6
    loader.close()


def test_the_latest_submission_wins_and_a_clear_cancels_a_build_in_progress():
    stage = FeedforwardStage(None, 8000.0)
    swaps = []
    loader = ModelLoader(stage, lambda m, d: swaps.append(m))
    slow = _Slow(_model(1e-4))
    loader.submit(slow)
    assert slow.started.wait(10.0)            # being built ...
    newer = _model(2e-4)
    loader.submit(newer)                      # ... when a newer one comes
    slow.go.set()
    assert loader.wait_idle(10.0)
    assert stage.model is newer and swaps == [newer]
    slow = _Slow(_model(3e-4))
    loader.submit(slow)
    assert slow.started.wait(10.0)
    loader.submit(None)                       # cleared at once, the build in progress dropped
    assert stage.model is None and stage.compute(0.3) == 0.0
    slow.go.set()
    assert loader.wait_idle(10.0) and stage.model is None and swaps == [newer]
    loader.close()


def test_a_failing_build_keeps_the_old_model_and_is_reported():
    old = _model(1e-4)
    stage = FeedforwardStage(old, 8000.0)
    swaps = []
    loader = ModelLoader(stage, lambda m, d: swaps.append((m, d)))

    class Broken(_Slow):
        def build_inverse(self, pause_s=0.0):
            raise MemoryError('no table for you')

    loader.submit(Broken(_model(2e-4)))
    assert loader.wait_idle(10.0)
    assert stage.model is old and swaps[0][0] is None and isinstance(swaps[0][1], MemoryError)
    loader.submit(_model(2e-4))               # the worker is still alive
    assert loader.wait_idle(10.0) and stage.model is not old
    loader.close()
