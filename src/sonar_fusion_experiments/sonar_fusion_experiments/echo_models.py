"""The sensor model's defaults for the simulator's echo models (an experiment's choice, not the
mapper's: a real sonar's defaults are :class:`fusion_mapper.sensor_model.SonarModel`'s own)."""
from __future__ import annotations

from fusion_mapper.sensor_model import SonarModel

AXIS_FOV_SCALE = 0.3       # the model's cone for axis echoes
ECHO_MODELS = ('axis', 'cone')


def model_for_echo(echo_model: str) -> SonarModel:
    """The defaults for simulated data of an echo model.

    The paper's ``axis`` echoes are traced along the beam's axis (plus the bearing noise): a
    reading says what lies on the axis, nothing of the rest of the cone. Spread over the whole 30
    degree cone, the free space of beams that pass beside a small obstacle erases it, and planned
    paths cross it (docs/experiments.md, "Safe paths"); the model's cone is therefore cut to 0.3 of
    the field of view (9 degrees, +-2.25 sigma of the 2 degree bearing noise), and a no-echo
    reading clears nothing (it too speaks only of the axis). A real sonar's echo, and the
    ``cone`` model's, may come from anywhere in the cone: full cone, clearing on.
    """
    if echo_model not in ECHO_MODELS:
        raise ValueError(f'echo_model must be one of {", ".join(ECHO_MODELS)}, got "{echo_model}"')
    if echo_model == 'axis':
        return SonarModel(clear_on_max_reading=False, fov_scale=AXIS_FOV_SCALE)
    return SonarModel()
