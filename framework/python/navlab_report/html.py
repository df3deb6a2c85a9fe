"""The report as a list of blocks, rendered to one self-contained HTML page
(no network, no external files but the figures and CSVs beside it) and to
Markdown (summary.md: the tables, for docs to include)."""
import html as _html

from . import markdown

STYLE = """
body { font-family: sans-serif; font-size: 14px; max-width: 1250px; margin: 1em auto;
       padding: 0 1em; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; } h2 { font-size: 1.3em; border-bottom: 1px solid #ccc;
     margin-top: 2em; } h3 { font-size: 1.1em; } h4 { font-size: 1em; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 12px; }
th, td { border: 1px solid #ccc; padding: 2px 6px; text-align: left; vertical-align: top; }
th { background: #f0f0f0; }
tr:nth-child(even) td { background: #fafafa; }
.tablewrap { overflow-x: auto; }
.csv { font-size: 11px; color: #666; margin-top: 0; }
figure { margin: 1em 0; } figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: 12px; color: #444; }
.warning { border: 2px solid #c00; background: #fff0f0; padding: 0.5em 1em; margin: 1em 0; }
.warning strong.title { color: #c00; }
.note { border: 1px solid #999; background: #f6f6f6; padding: 0.4em 1em; margin: 0.8em 0; }
code { background: #f3f3f3; padding: 0 2px; }
nav ul { columns: 3; font-size: 13px; }
#report-check { font-size: 11px; color: #888; }
"""

# Counts the images that loaded and the errors of the page, into #report-check
# (the browser test reads it from the dumped DOM).
CHECK_SCRIPT = """
(function () {
  var errors = [];
  window.addEventListener('error', function (e) {
    var t = e.target;
    errors.push(t && t.tagName ? t.tagName + ' ' + (t.getAttribute('src') || '')
                               : String(e.message));
  }, true);
  window.addEventListener('load', function () {
    var imgs = document.images, ok = 0, bad = [];
    for (var i = 0; i < imgs.length; i++) {
      if (imgs[i].complete && imgs[i].naturalWidth > 0) ok++;
      else bad.push(imgs[i].getAttribute('src'));
    }
    document.getElementById('report-check').textContent =
      'images loaded: ' + ok + ' of ' + imgs.length +
      (bad.length ? '; not loaded: ' + bad.join(' ') : '') +
      '; errors: ' + errors.length + (errors.length ? ': ' + errors.join(' | ') : '');
  });
})();
"""


def esc(s):
    return _html.escape(str(s), quote=True)


class Document:
    def __init__(self, figures=True):
        self.blocks = []
        self.figures = figures

    def h(self, level, text, anchor, md=True):
        self.blocks.append(("h", level, text, anchor, md))

    def p(self, text, md=True):
        self.blocks.append(("p", text, md))

    def ul(self, items, md=True):
        if items:
            self.blocks.append(("ul", list(items), md))

    def warning(self, items, md=True):
        """A visible box; items: Markdown inline texts."""
        if items:
            self.blocks.append(("warn", list(items), md))

    def note(self, text, md=False):
        self.blocks.append(("note", text, md))

    def table(self, header, rows, csv=None, md=True):
        """header, rows: Markdown inline texts; csv: the file with the data."""
        self.blocks.append(("table", list(header), [list(r) for r in rows], csv, md))

    def figure(self, name, caption):
        if self.figures:
            self.blocks.append(("figure", name, caption))

    def raw(self, html_text):
        self.blocks.append(("raw", html_text))

    # ------------------------------------------------------------ HTML
    def render_html(self, title, link_map=None):
        il = lambda t: markdown.inline(t, link_map)  # noqa: E731
        body = []
        toc = [(b[2], b[3]) for b in self.blocks if b[0] == "h" and b[1] == 2]
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                _, level, text, anchor, _ = b
                body.append(f'<h{level} id="{esc(anchor)}">{il(text)}</h{level}>')
                if level == 1 and toc:
                    body.append("<nav><ul>" + "".join(
                        f'<li><a href="#{esc(a)}">{il(t)}</a></li>' for t, a in toc)
                        + "</ul></nav>")
            elif kind == "p":
                body.append(f"<p>{il(b[1])}</p>")
            elif kind == "ul":
                body.append("<ul>" + "".join(f"<li>{il(t)}</li>" for t in b[1]) + "</ul>")
            elif kind == "warn":
                body.append('<div class="warning"><strong class="title">Warning</strong><ul>'
                            + "".join(f"<li>{il(t)}</li>" for t in b[1]) + "</ul></div>")
            elif kind == "note":
                body.append(f'<div class="note">{il(b[1])}</div>')
            elif kind == "table":
                _, header, rows, csv, _ = b
                t = ['<div class="tablewrap"><table><thead><tr>'
                     + "".join(f"<th>{il(h)}</th>" for h in header) + "</tr></thead><tbody>"]
                for r in rows:
                    t.append("<tr>" + "".join(f"<td>{il(c)}</td>" for c in r) + "</tr>")
                t.append("</tbody></table></div>")
                if csv:
                    t.append(f'<p class="csv">data: <a href="{esc(csv)}">{esc(csv)}</a></p>')
                body.append("".join(t))
            elif kind == "figure":
                _, name, caption = b
                body.append(f'<figure><img src="{esc(name)}.png" alt="{esc(name)}">'
                            f"<figcaption>{il(caption)} (<a href=\"{esc(name)}.svg\">SVG</a>, "
                            f"<a href=\"{esc(name)}.png\">PNG</a>)</figcaption></figure>")
            elif kind == "raw":
                body.append(b[1])
        return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
                f"<title>{esc(title)}</title>\n<style>{STYLE}</style>\n"
                f"<script>{CHECK_SCRIPT}</script>\n</head>\n<body>\n"
                + "\n".join(body)
                + '\n<footer><pre id="report-check">page check: pending</pre></footer>\n'
                "</body>\n</html>\n")

    # ------------------------------------------------------------ Markdown
    def render_md(self):
        out = []
        for b in self.blocks:
            kind = b[0]
            if kind in ("figure", "raw") or not b[-1]:
                continue
            if kind == "h":
                out += ["#" * b[1] + " " + b[2], ""]
            elif kind == "p":
                out += [b[1], ""]
            elif kind == "ul":
                out += [f"- {t}" for t in b[1]] + [""]
            elif kind == "warn":
                out += [f"- **WARNING: {t}**" for t in b[1]] + [""]
            elif kind == "note":
                out += [b[1], ""]
            elif kind == "table":
                _, header, rows, _, _ = b
                cell = lambda c: str(c).replace("|", "\\|").replace("\n", " ")  # noqa: E731
                out.append("| " + " | ".join(cell(h) for h in header) + " |")
                out.append("| " + " | ".join("---" for _ in header) + " |")
                out += ["| " + " | ".join(cell(c) for c in r) + " |" for r in rows]
                out.append("")
        return "\n".join(out).rstrip("\n") + "\n"


def measures_page(markdown_text, title):
    body, ids = markdown.render(markdown_text)
    page = ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{esc(title)}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n"
            '<p><a href="index.html">back to the report</a></p>\n'
            + body + "</body>\n</html>\n")
    return page, ids
