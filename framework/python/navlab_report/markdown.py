"""A small Markdown subset to HTML: what docs/measures.md and the report's
own text use. Blocks: ATX headings (with GitHub's ids), paragraphs, `-`/`*`
and numbered lists (one level, continuation lines indented), pipe tables
(with `\\|` escapes; a row whose first cell starts with a code span gets that
code as its id, unless a heading has it) and fenced code. Inline: code spans,
**bold**, *italic*, [text](url). Everything else is escaped text."""
import html
import re

_BOLD = re.compile(r"\*\*(.+?)\*\*")
_ITALIC = re.compile(r"(?<![\w*])\*(?!\s)(.+?)(?<!\s)\*(?![\w*])")


def slugify(text):
    """GitHub's heading id: lower case, punctuation dropped, spaces to dashes."""
    t = re.sub(r"`", "", text).strip().lower()
    t = re.sub(r"[^\w\- ]", "", t)
    return t.replace(" ", "-")


_TOKEN = re.compile(r"(`[^`]*`)|\[((?:`[^`]*`|[^\]`])+)\]\(([^)\s]+)\)")


def _plain(s):
    s = html.escape(s, quote=False).replace("\\|", "|")
    s = _BOLD.sub(r"<strong>\1</strong>", s)
    return _ITALIC.sub(r"<em>\1</em>", s)


def inline(text, link_map=None):
    """Inline Markdown to HTML: code spans, links (whose text may hold code),
    **bold**, *italic*. link_map(url) may rewrite link targets."""
    text, out, pos = str(text), [], 0
    for m in _TOKEN.finditer(text):
        out.append(_plain(text[pos:m.start()]))
        if m.group(1):
            out.append("<code>" + html.escape(m.group(1)[1:-1], quote=False) + "</code>")
        else:
            url = link_map(m.group(3)) if link_map else m.group(3)
            out.append(f'<a href="{html.escape(url)}">{inline(m.group(2))}</a>')
        pos = m.end()
    out.append(_plain(text[pos:]))
    return "".join(out)


def split_row(line):
    """Cells of a pipe-table row, `\\|` kept inside cells."""
    body = line.strip()
    if body.startswith("|"):
        body = body[1:]
    if body.endswith("|") and not body.endswith("\\|"):
        body = body[:-1]
    cells, cur, i, in_code = [], [], 0, False
    while i < len(body):
        ch = body[i]
        if ch == "\\" and i + 1 < len(body) and body[i + 1] == "|":
            cur.append("\\|")
            i += 2
            continue
        if ch == "`":
            in_code = not in_code
        if ch == "|" and not in_code:
            cells.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
        i += 1
    cells.append("".join(cur).strip())
    return cells


def _is_separator(line):
    return bool(re.fullmatch(r"\|?\s*:?-{3,}:?\s*(\|\s*:?-{3,}:?\s*)*\|?", line.strip()))


def _code_cell(cell):
    """Text of the code span a cell starts with, `\\|` unescaped; or None."""
    m = re.match(r"`([^`]+)`", cell)
    return m.group(1) if m else None


_ANCHOR = re.compile(r'\s*<a id="([\w\-.]+)"></a>\s*')


def _anchor_cell(cell):
    """(id, rest) of a cell that starts with an HTML anchor `<a id="X"></a>`
    (how a table row gets an anchor on GitHub); else (None, cell)."""
    m = _ANCHOR.match(cell)
    return (m.group(1), cell[m.end():]) if m else (None, cell)


def render(text, link_map=None):
    """Markdown text -> (HTML body, list of ids)."""
    lines = text.splitlines()
    heading_ids, seen = [], {}
    for line in lines:
        m = re.match(r"(#{1,6})\s+(.*)", line)
        if m:
            base = slugify(m.group(2))
            k = seen.get(base, 0)
            seen[base] = k + 1
            heading_ids.append(base if k == 0 else f"{base}-{k}")
    ids = set(heading_ids)
    out, i, h = [], 0, 0
    para = []

    def flush():
        if para:
            out.append("<p>" + inline(" ".join(s.strip() for s in para), link_map) + "</p>")
            para.clear()

    while i < len(lines):
        line = lines[i]
        if line.startswith("```"):
            flush()
            j = i + 1
            while j < len(lines) and not lines[j].startswith("```"):
                j += 1
            out.append("<pre><code>" + html.escape("\n".join(lines[i + 1:j]), quote=False)
                       + "</code></pre>")
            i = j + 1
            continue
        m = re.match(r"(#{1,6})\s+(.*)", line)
        if m:
            flush()
            level = len(m.group(1))
            out.append(f'<h{level} id="{heading_ids[h]}">{inline(m.group(2), link_map)}'
                       f"</h{level}>")
            h += 1
            i += 1
            continue
        if line.strip().startswith("|") and i + 1 < len(lines) and _is_separator(lines[i + 1]):
            flush()
            header = split_row(line)
            rows = []
            i += 2
            while i < len(lines) and lines[i].strip().startswith("|"):
                rows.append(split_row(lines[i]))
                i += 1
            t = ["<table><thead><tr>" + "".join(f"<th>{inline(c, link_map)}</th>"
                                                 for c in header) + "</tr></thead><tbody>"]
            for r in rows:
                anchor = None
                if r:
                    anchor, r[0] = _anchor_cell(r[0])
                rid = anchor or (_code_cell(r[0]) if r else None)
                attr = ""
                if rid and rid not in ids and re.fullmatch(r"[\w\-.]+", rid):
                    ids.add(rid)
                    attr = f' id="{html.escape(rid)}"'
                t.append(f"<tr{attr}>" + "".join(f"<td>{inline(c, link_map)}</td>" for c in r)
                         + "</tr>")
            t.append("</tbody></table>")
            out.append("".join(t))
            continue
        lm = re.match(r"(\s*)([-*]|\d+\.)\s+(.*)", line)
        if lm and (not para or lm.group(2) in ("-", "*", "1.")):
            flush()
            ordered = lm.group(2)[0].isdigit()
            items = []
            while i < len(lines):
                lm = re.match(r"(\s*)([-*]|\d+\.)\s+(.*)", lines[i])
                if lm and (lm.group(2)[0].isdigit()) == ordered and len(lm.group(1)) < 2:
                    items.append([lm.group(3)])
                elif items and lines[i].startswith(("  ", "\t")) and lines[i].strip():
                    items[-1].append(lines[i].strip())
                else:
                    break
                i += 1
            tag = "ol" if ordered else "ul"
            out.append(f"<{tag}>" + "".join("<li>" + inline(" ".join(it), link_map) + "</li>"
                                            for it in items) + f"</{tag}>")
            continue
        if not line.strip():
            flush()
        else:
            para.append(line)
        i += 1
    flush()
    return "\n".join(out) + "\n", sorted(ids)
