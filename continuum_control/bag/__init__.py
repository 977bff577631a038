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
Recording and reading bags (rosbag2, MCAP storage), with no ROS: one concern a file.

- :mod:`.writer`: :class:`BagSink`, the kill-safe bag writer (the recorder node feeds it);
- :mod:`.qos`: offered QoS profiles in rosbag2's metadata form;
- :mod:`.runconfig`: the run configuration (one layout, one writer, one parser);
- :mod:`.repair`: counts from ``metadata.yaml``, repair of a cut file;
- :mod:`.reader`: :func:`load`, :func:`inspect`, :func:`iter_raw`, on top of
  :mod:`.locate` (which files), :mod:`.mcapread` (MCAP records), :mod:`.collect`
  (batches per topic), :mod:`.decode` / :mod:`.layout` (CDR to numpy), :mod:`.series`
  (the results) and :mod:`.names` (topic names);
- :mod:`.export`: :func:`~.export.write_run_bag`, a RunLog written through
  :class:`BagSink` as the recorder writes a run;
- :mod:`.encode`: writer-side CDR encoders; :mod:`.types`: the typestore;
  :mod:`.errors`: :class:`BagError`, :class:`BagWarning`.
"""
from .encode import encode_diagnostics, encode_fixed
from .errors import BagError, BagWarning
from .msgtypes import message_definition, serialize, typestore
from .qos import qos_dict, qos_dict_from_profile, table_qos_dict
from .reader import inspect, iter_raw, load, READERS
from .repair import read_bag_stats, repair_bag
from .runconfig import config_yaml, make_run_config, parse_run_config
from .series import Bag, BagInfo, RawMessage, TopicSeries
from .writer import BagSink

__all__ = [
    'Bag', 'BagError', 'BagInfo', 'BagSink', 'BagWarning', 'READERS', 'RawMessage',
    'TopicSeries', 'config_yaml', 'encode_diagnostics', 'encode_fixed', 'inspect', 'iter_raw',
    'load', 'make_run_config', 'message_definition', 'parse_run_config', 'qos_dict',
    'qos_dict_from_profile', 'read_bag_stats', 'repair_bag', 'serialize', 'table_qos_dict',
    'typestore',
]
