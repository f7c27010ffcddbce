"""Griffe extension: the reStructuredText idioms of the docstrings, shown as Markdown.

The code's docstrings read well in ``help()`` and use a few reST idioms that Markdown would show
literally; before mkdocstrings renders them this extension rewrites

* roles ``:class:`~a.b.C```, ``:func:`a.b```, ``:data:`x```, ... as code spans (`` `C` ``,
  `` `a.b` ``; ``~`` keeps the last name, ``text <target>`` the text);
* a paragraph ending in ``::`` (a literal block follows) to end in ``:``;
* simple tables (between ``=====  ====`` borders) as fenced text blocks, aligned as written;
* an argument entry naming several parameters (``sx, sy: sensor position``) as one entry per name
  (the second ``sy: as sx``), so the Google-style parser can check each name against the signature.

The docstrings themselves stay as they are.
"""

from __future__ import annotations

import re

import griffe

ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|data|attr|obj|exc|const|ref|term):`([^`]+)`")
TABLE_BORDER = re.compile(r"^\s*=+(?:\s+=+)+\s*$")
SECTION = re.compile(r"^(\s*)(Args|Arguments|Parameters|Keyword Args|Other Parameters):\s*$")
GROUPED = re.compile(r"^(\s+)([A-Za-z_]\w*(?:\s*,\s*[A-Za-z_]\w*)+)(\s*(?:\([^)]*\))?:\s.*)$")


def _role(match: re.Match) -> str:
    target = match.group(1).strip()
    if "<" in target and target.endswith(">"):
        return f"`{target.split('<', 1)[0].strip()}`"
    if target.startswith("~"):
        target = target[1:].rsplit(".", 1)[-1]
    return f"`{target.lstrip('.')}`"


def _fence_tables(text: str) -> str:
    """Wrap each reST simple table in a fence: from a border line to the border line that a blank
    line (or the end) follows — a header's underline is followed by rows, the closing border is not."""
    lines = text.split("\n")
    out: list[str] = []
    i = 0
    while i < len(lines):
        if TABLE_BORDER.match(lines[i]):
            end = next((j for j in range(i + 1, len(lines)) if TABLE_BORDER.match(lines[j])
                        and (j + 1 == len(lines) or not lines[j + 1].strip())), None)
            if end is not None:
                indent = len(lines[i]) - len(lines[i].lstrip())
                block = [line[indent:] for line in lines[i:end + 1]]
                out += [" " * indent + "```text", *(" " * indent + b for b in block), " " * indent + "```"]
                i = end + 1
                continue
        out.append(lines[i])
        i += 1
    return "\n".join(out)


def _split_grouped(text: str) -> str:
    out: list[str] = []
    section_indent = None
    pending: list[str] = []  # the "name: as first." entries, written after the grouped entry's last line
    pending_indent = 0
    for line in text.split("\n"):
        indent = len(line) - len(line.lstrip())
        if pending and line.strip() and indent <= pending_indent:
            out += pending
            pending = []
        head = SECTION.match(line)
        if head:
            section_indent = len(head.group(1))
        elif section_indent is not None and line.strip() and indent <= section_indent:
            section_indent = None
        grouped = GROUPED.match(line) if section_indent is not None else None
        if grouped:
            lead, names, rest = grouped.groups()
            first, *others = [n.strip() for n in names.split(",")]
            out.append(f"{lead}{first}{rest}")
            pending, pending_indent = [f"{lead}{name}: as `{first}`." for name in others], len(lead)
        else:
            out.append(line)
    return "\n".join(out + pending)


def markdown_of(docstring: str) -> str:
    text = _split_grouped(ROLE.sub(_role, docstring))
    text = re.sub(r"(\S)::\n", r"\1:\n", text)  # "... as follows::" -> "... as follows:"
    text = re.sub(r"^(\s*)::\n", r"\n", text, flags=re.MULTILINE)  # a lone "::" line
    return _fence_tables(text)


class RstRoles(griffe.Extension):
    def on_object(self, *, obj, loader, **kwargs) -> None:  # every object below a top-level package
        if obj.is_alias or obj.docstring is None:
            return
        obj.docstring.value = markdown_of(obj.docstring.value)

    def on_package(self, *, pkg, loader, **kwargs) -> None:  # a top-level package itself
        self.on_object(obj=pkg, loader=loader)
