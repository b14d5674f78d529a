"""Griffe extension of the documentation build: free-text docstrings read as the code means them.

The project's docstrings are plain text that Markdown mostly renders as written. A few patterns
of plain text are Markdown syntax, and would change what a line says; this extension rewrites
them in every docstring before mkdocstrings renders it (the source files are not touched):

* a line that continues a sentence and starts with ">" (``heat\\n>= 0``) would open a block
  quote and lose its ">": the ">" is escaped;
* a doctest (lines starting with ">>>") written flush with the text would become nested block
  quotes: it is fenced as a ``pycon`` code block;
* a continuation line starting with "- " or "+ " (a formula broken before a minus sign) would
  become a list item inside a list: the sign is escaped (outside a list, Python-Markdown needs a
  blank line before a list, so nothing changes there);
* a continuation line starting with "#" would become a heading: the "#" is escaped;
* the star of the critical amplitude (2A*, A*) would pair with the next one into emphasis, and
  a token such as <v_g> would be swallowed as an HTML tag: both are escaped (outside inline
  code).

Lines inside code blocks (fenced, or indented by 4 more than the text they follow) are left
alone. Registered in ``mkdocs.yml`` (the python handler's ``extensions``).
"""

from __future__ import annotations

import re

import griffe

LIST_ITEM = re.compile(r"^(\s*)([*+-]|\d+[.)])\s+")
#: The critical amplitude's star (2A*, A*): Markdown would pair two of them into emphasis.
STAR = re.compile(r"(?<![\\\w*])(2?A)\*(?!\*)")
CODE_SPAN = re.compile(r"(`+)(.+?)\1")
#: An HTML-like token that is not HTML (<v_g>, <s>): Markdown would swallow it as a tag.
NOT_A_TAG = re.compile(r"<(?!/?(?:a|b|i|p|br|em|strong|code|sub|sup|span|div|img|kbd)\b)([A-Za-z_][^\s<>`]*)>")


def escape_text(line: str) -> str:
    """Escape, outside inline code, the stars of 2A* / A* and the HTML-like tokens of a line."""
    out, pos = [], 0
    for m in CODE_SPAN.finditer(line):
        out.append(_escape(line[pos:m.start()]))
        out.append(m.group(0))
        pos = m.end()
    out.append(_escape(line[pos:]))
    return "".join(out)


def _escape(text: str) -> str:
    return NOT_A_TAG.sub(r"&lt;\1&gt;", STAR.sub(r"\1\\*", text))


def _indent(line: str) -> int:
    return len(line) - len(line.lstrip(" "))


def rewrite(text: str) -> str:
    lines = text.split("\n")
    out: list[str] = []
    in_fence = False
    code_indent = None          # indentation of the indented code block we are in, if any
    text_indent = 0             # content indentation of the last text line
    prev = ""                   # the previous line (as written)
    item = None                 # the list item we are in: (marker indent, content indent)
    i = 0
    while i < len(lines):
        line = lines[i]
        stripped = line.strip()
        ind = _indent(line)
        if stripped.startswith("```") or stripped.startswith("~~~"):
            in_fence = not in_fence
            out.append(line)
            prev = line
            i += 1
            continue
        if in_fence:
            out.append(line)
            prev = line
            i += 1
            continue
        if not stripped:
            out.append(line)
            prev = line
            i += 1
            continue
        if code_indent is not None and ind >= code_indent:
            out.append(line)
            prev = line
            i += 1
            continue
        code_indent = None
        if not prev.strip() and ind >= text_indent + 4 and out:
            code_indent = ind           # an indented code block starts here
            out.append(line)
            prev = line
            i += 1
            continue
        continues = bool(prev.strip())  # a continuation line of the paragraph above
        if stripped.startswith(">>>"):
            block = []
            while i < len(lines) and lines[i].strip():
                block.append(lines[i])
                i += 1
            pad = " " * ind
            out += ([""] if continues else []) + [pad + "```pycon"]
            out += [pad + b[ind:] if b[:ind].strip() == "" else b for b in block] + [pad + "```"]
            prev = out[-1]
            text_indent = ind
            continue
        m = LIST_ITEM.match(line)
        if item is not None and not continues and not m and ind < item[1]:
            item = None                 # a paragraph after the list
        if continues and stripped.startswith(">"):
            line = line[:ind] + "\\" + line[ind:]
        elif continues and stripped.startswith("#"):
            line = line[:ind] + "\\" + line[ind:]
        elif (continues and m and m.group(2) in "-+" and not LIST_ITEM.match(prev)
              and (item is None or ind >= item[1])):
            # inside the current item's text (or outside any list): a hanging sign, not an item
            line = line[:ind] + "\\" + line[ind:]
        elif m:
            item = (ind, len(m.group(0)))   # (marker indentation, content indentation)
            text_indent = item[1]
        elif not continues:
            text_indent = ind
        out.append(escape_text(line))
        prev = line
        i += 1
    return "\n".join(out)


class FreeTextDocstrings(griffe.Extension):
    """Rewrites the docstring of every object of a loaded package (see the module docstring)."""

    def on_package(self, *, pkg: griffe.Module, **kwargs) -> None:
        seen = set()
        stack = [pkg]
        while stack:
            obj = stack.pop()
            if id(obj) in seen or obj.is_alias:
                continue
            seen.add(id(obj))
            if obj.docstring is not None:
                obj.docstring.value = rewrite(obj.docstring.value)
            stack.extend(m for m in obj.members.values() if not m.is_alias)
