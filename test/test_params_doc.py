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

"""doc/parameters.md is generated from the nodes' declarations and must be up to date."""

from hasel_ssm_ros.nodes import params_doc
from hasel_ssm_ros.nodes.shared_limits import SHARED


def test_doc_parameters_md_is_what_the_declarations_give():
    text = params_doc.render()
    with open(params_doc.DOC_PATH, encoding='utf-8') as f:
        on_disk = f.read()
    assert on_disk == text, \
        f'doc/parameters.md is out of date: run {params_doc.COMMAND} to regenerate it'


def test_the_doc_lists_each_shared_parameter_once_before_the_node_tables():
    nodes = params_doc.collect()
    text = params_doc.render(nodes)
    first_node = text.index('\n## joint_sim\n')
    for name, (default, description, _, _) in SHARED.items():
        row = [ln for ln in text.splitlines() if ln.startswith(f'| `{name}` |')]
        assert len(row) == 1 and text.index(row[0]) < first_node, name
        assert description.replace('|', '\\|') in row[0]
    # every declared parameter of every node is in the file
    for node, rows in nodes.items():
        section = text[text.index(f'\n## {node}\n'):]
        for name, *_ in rows:
            assert f'`{name}`' in section, (node, name)
