# Copyright 2026 continuum_control maintainers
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
Every simulated plant, by its ``plant`` parameter value (:data:`PLANTS`), and :func:`make_plant`.

The quasi-static surrogate and mechanics model (:mod:`.quasistatic`) and the MuJoCo robot
(:mod:`.mujoco_plant`; ``mujoco`` itself is imported only when one is built).

The plant interface is re-exported here (:class:`Plant`, :class:`Measurement`, the
errors and the quasi-static models' functions), where the package has always imported it.
The parameter table's ``plant`` choices are :data:`.plant_rules.PLANT_NAMES` (the table
sits below the plants); ``test_registries`` holds the two equal.
"""
from __future__ import annotations

from typing import Mapping

from .mujoco_plant import MujocoPlant
from .params import Config
from .plant_rules import HARDWARE
from .quasistatic import (  # noqa: F401
    _config,
    arc_points,
    arc_tip_3d,
    backbone_load,
    Measurement,
    MechanicsPlant,
    Plant,
    PlantFailure,
    PlantInputError,
    surrogate_jacobian_of,
    surrogate_map,
    SurrogatePlant,
    tendon_solve,
)

#: every simulated plant, by its ``plant`` parameter value: the parameter table's choices
#: (:data:`.plant_rules.PLANT_NAMES`), the command lines' ``--plant`` and
#: :func:`make_plant` read this. A new plant is a :class:`Plant` subclass, its parameter
#: rows (``core/params.py``), its name in ``core/plant_rules.py`` and one entry here.
PLANTS: dict[str, type[Plant]] = {
    'surrogate': SurrogatePlant,
    'mechanics': MechanicsPlant,
    'mujoco': MujocoPlant,
}


def make_plant(cfg: Config | Mapping | None = None) -> Plant:
    """Return the plant the config asks for (``plant``: a name of :data:`PLANTS`)."""
    c = _config(cfg)
    if c['plant'] == HARDWARE:
        raise PlantFailure('plant = hardware is a robot behind its topics: only the plant '
                           'node drives it (ros2 run continuum_control plant, the bringup, '
                           'the launch file), not the in-process loop')
    return PLANTS[c['plant']](c)
