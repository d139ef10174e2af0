"""README.md and doc/: the generated parameter reference, links, stamps and the CI command.

README.md is the front page (at most 200 lines); the documentation lives in doc/. Every
table under doc/results/ records a measurement and follows a stamp line of the form

    > Measured: YYYY-MM-DD; commit: <7+ hex>[ notes]; machine: <machine>; command: `<cmd>`

with only blank lines between the stamp and the table.
"""

import glob
import os
import re

import pytest

from tether_formation.tools.param_docs import render

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
README = os.path.join(ROOT, 'README.md')
DOC = os.path.join(ROOT, 'doc')
MAX_README_LINES = 200

STAMP = re.compile(
    r'^> Measured: (?P<date>\d{4}-\d{2}-\d{2}); '
    r'commit: (?P<commit>[0-9a-f]{7,40})\b[^;]*; '
    r'machine: (?P<machine>[^;]+); '
    r'command: `(?P<command>[^`]+)`$')
LINK = re.compile(r'!?\[[^\]]*\]\(([^)\s]+)(?:\s+"[^"]*")?\)')
FORBIDDEN = [
    (re.compile(r'SPEC\.md', re.IGNORECASE), 'names SPEC.md'),
    (re.compile(r'\bissues?\s*#?\d+', re.IGNORECASE), 'names an issue number'),
    (re.compile(r'(?<![\w&/])#\d+\b'), 'names an issue number (#<digits>)'),
]


def read(path):
    with open(path, encoding='utf-8') as f:
        return f.read()


def doc_files():
    """Return README.md and every Markdown file under doc/."""
    files = sorted(glob.glob(os.path.join(DOC, '**', '*.md'), recursive=True))
    return [README] + files


def rel(path):
    return os.path.relpath(path, ROOT)


def without_code(text):
    """Return the text with fenced code blocks and inline code blanked out (lines kept)."""
    out, fenced = [], False
    for line in text.split('\n'):
        if line.lstrip().startswith('```'):
            fenced = not fenced
            out.append('')
            continue
        out.append('' if fenced else re.sub(r'`[^`]*`', '``', line))
    return '\n'.join(out)


def slug(heading):
    """Return GitHub's anchor of a Markdown heading."""
    text = re.sub(r'[^\w\- ]', '', heading.strip().lower())
    return text.replace(' ', '-')


def anchors(path):
    """Return the anchors of the headings of the Markdown file ``path``."""
    seen = {}
    result = set()
    for line in without_code(read(path).replace('`', '')).split('\n'):
        match = re.match(r'^#{1,6}\s+(.*?)\s*#*\s*$', line)
        if not match:
            continue
        base = slug(match.group(1))
        count = seen.get(base, 0)
        seen[base] = count + 1
        result.add(base if count == 0 else f'{base}-{count}')
    return result


def tables(text):
    """Return the lines of ``text`` and the index of the header line of each table."""
    lines = text.split('\n')
    found = []
    fenced = False
    for i, line in enumerate(lines):
        if line.lstrip().startswith('```'):
            fenced = not fenced
        if fenced or i + 1 >= len(lines):
            continue
        starts = line.startswith('|') and (i == 0 or not lines[i - 1].startswith('|'))
        if starts and re.match(r'^\|(\s*:?-{3,}:?\s*\|)+\s*$', lines[i + 1]):
            found.append(i)
    return lines, found


def test_parameter_reference_is_current():
    text = read(os.path.join(DOC, 'parameters.md'))
    start = text.index('<!-- parameters -->\n') + len('<!-- parameters -->\n')
    end = text.index('<!-- /parameters -->')
    assert text[start:end] == render(), (
        'doc/parameters.md is out of date: regenerate it with '
        'python -m tether_formation.tools.param_docs --write doc/parameters.md')


def test_readme_is_a_front_page():
    lines = read(README).split('\n')
    if lines and lines[-1] == '':
        lines.pop()
    assert len(lines) <= MAX_README_LINES, (
        f'README.md has {len(lines)} lines, at most {MAX_README_LINES}: move detail to doc/')


def test_readme_names_the_test_command_used_by_ci():
    readme = read(README)
    ci = read(os.path.join(ROOT, '.ci', 'run'))
    assert 'scripts/test.sh' in readme, 'README.md must name scripts/test.sh'
    assert re.search(r'^\s*(exec\s+)?scripts/test\.sh\b', ci, re.MULTILINE), (
        '.ci/run must call scripts/test.sh')


@pytest.mark.parametrize('path', doc_files(), ids=rel)
def test_relative_links_resolve(path):
    broken = []
    for target in LINK.findall(without_code(read(path))):
        if re.match(r'^[a-z][a-z0-9+.-]*:', target, re.IGNORECASE):
            continue  # http:, https:, mailto:
        name, _, anchor = target.partition('#')
        resolved = os.path.normpath(os.path.join(os.path.dirname(path), name)) if name \
            else path
        if not os.path.exists(resolved):
            broken.append(f'{target}: no file {rel(resolved)}')
        elif anchor and resolved.endswith('.md') and anchor not in anchors(resolved):
            broken.append(f'{target}: no heading #{anchor} in {rel(resolved)}')
    assert not broken, f'{rel(path)}: broken links: {broken}'


@pytest.mark.parametrize('path', doc_files(), ids=rel)
def test_no_brief_or_issue_references(path):
    found = []
    for number, line in enumerate(read(path).split('\n'), 1):
        for pattern, what in FORBIDDEN:
            if pattern.search(line):
                found.append(f'line {number} {what}: {line.strip()[:80]}')
    assert not found, f'{rel(path)}: {found}'


def test_results_pages_exist():
    assert glob.glob(os.path.join(DOC, 'results', '*.md')), 'doc/results/ has no pages'


@pytest.mark.parametrize(
    'path', sorted(glob.glob(os.path.join(DOC, 'results', '*.md'))), ids=rel)
def test_every_results_table_is_stamped(path):
    lines, starts = tables(read(path))
    unstamped = []
    for i in starts:
        j = i - 1
        while j >= 0 and not lines[j].strip():
            j -= 1
        if j < 0 or not STAMP.match(lines[j]):
            unstamped.append(f'table at line {i + 1} ({lines[i][:60]})')
    assert not unstamped, (
        f'{rel(path)}: tables without a stamp line '
        '"> Measured: YYYY-MM-DD; commit: <hex>; machine: ...; command: `...`" '
        f'before them: {unstamped}')


def test_stamp_format_is_checked():
    good = ('> Measured: 2026-12-17; commit: e91faa0; machine: 2-core x86_64, 24 GiB; '
            'command: `scripts/sweep.sh`')
    assert STAMP.match(good)
    assert STAMP.match(good.replace('e91faa0', 'e91faa0 (the lqr rows), 7c75232'))
    for bad in (good.replace('2026-12-17', '17 Dec 2026'),
                good.replace('e91faa0', 'e91f'),
                good.replace('`scripts/sweep.sh`', 'scripts/sweep.sh'),
                good.replace('machine: 2-core x86_64, 24 GiB; ', '')):
        assert not STAMP.match(bad), bad
