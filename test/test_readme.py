"""README.md keeps the parameter reference generated from the nodes' schemas."""

import os

from tether_formation.tools.param_docs import render

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_readme_parameter_reference_is_current():
    with open(os.path.join(ROOT, 'README.md'), encoding='utf-8') as f:
        text = f.read()
    start = text.index('<!-- parameters -->\n') + len('<!-- parameters -->\n')
    end = text.index('<!-- /parameters -->')
    assert text[start:end] == render(), (
        'README.md is out of date: regenerate the block with '
        'python -m tether_formation.tools.param_docs')


def test_readme_names_the_test_command_used_by_ci():
    with open(os.path.join(ROOT, 'README.md'), encoding='utf-8') as f:
        readme = f.read()
    with open(os.path.join(ROOT, '.ci', 'run'), encoding='utf-8') as f:
        ci = f.read()
    assert 'scripts/test.sh' in readme and 'scripts/test.sh' in ci
