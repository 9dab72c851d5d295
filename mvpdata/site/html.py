"""The site's building blocks: a writer that puts every file inside the site through no link, the
page frame (jinja2, autoescaped), sortable tables, pictures and plotly's 3D scatter.

Every page is self-contained offline: its stylesheet, its script and plotly's library are files
of the site (plotly's written once, from the installed package), nothing is fetched at view time,
and no page names an outside URL. The same inputs give the same bytes: no dates, fixed element
ids, PNGs without timestamps, numbers rounded before they are written."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from mvpdata.core.files import LinkRefused, atomic_write, write_figure, write_image

CSS = """body{font:14px/1.45 system-ui,sans-serif;margin:1.2em 2em;color:#222;max-width:1400px}
nav{font-size:13px;margin-bottom:.6em}h1{font-size:21px}h2{font-size:17px;margin-top:1.6em}
table{border-collapse:collapse;margin:.5em 0 1em;font-size:13px}td,th{border:1px solid #ccc;padding:2px 7px;
text-align:left;vertical-align:top}th{background:#f3f3f3}th.sortable{cursor:pointer}th.sortable:after{content:" \\2195";
color:#999}tr.failed td,td.failed{background:#fde8e8}td.ok{background:#e8f6e8}.num{text-align:right}
img{image-rendering:pixelated;border:1px solid #ddd;max-width:100%}figure{display:inline-block;margin:.3em 1em .8em 0}
figcaption{font-size:12px;color:#555}pre{background:#f7f7f7;padding:.6em;overflow:auto;max-height:28em;font-size:12px}
.plot3d{width:460px;height:380px;display:inline-block;border:1px solid #ddd;margin:.3em;background:#5b6270}
.muted{color:#777}.plot2d{width:100%;max-width:1100px;height:230px}input.filter{margin:.2em 0;width:18em}
.player .controls{position:sticky;top:0;background:#fff;padding:.3em 0;z-index:2}.player .controls button{margin-right:.2em}
.player .scrub{width:420px;vertical-align:middle}.player canvas{width:256px;height:256px;image-rendering:pixelated;
border:1px solid #ddd}.player .readout{font-size:13px;font-variant-numeric:tabular-nums}
"""

#: the site's one script (no page holds a script of its own; every value it reads is a data-*
#: attribute the page wrote escaped): sortable tables, a filter over any table of more than 10 rows,
#: each 3D view drawn while it is on screen (within 300 px) and freed after, the 2D line charts, the
#: episode player; marks the page ready (and performance marks mvp-ready, mvp-3d for the tests' timing)
JS = r"""(function(){
function cellv(r,i){var c=r.cells[i];return c?(c.dataset.v||c.textContent):"";}
document.querySelectorAll("table.sortable").forEach(function(t){
  t.querySelectorAll("th").forEach(function(th,i){th.classList.add("sortable");th.addEventListener("click",function(){
    var body=t.tBodies[0],rows=Array.prototype.slice.call(body.rows),up=th.dataset.dir!=="up";th.dataset.dir=up?"up":"down";
    rows.sort(function(a,b){var x=cellv(a,i),y=cellv(b,i),p=parseFloat(x),q=parseFloat(y),
      c=(!isNaN(p)&&!isNaN(q))?p-q:x.localeCompare(y);return up?c:-c;});
    rows.forEach(function(r){body.appendChild(r);});});});
  var rows=t.tBodies[0]?t.tBodies[0].rows:[];
  if(rows.length>10){var box=document.createElement("input");box.type="search";box.className="filter";
    box.placeholder="filter "+rows.length+" rows";box.setAttribute("aria-label","filter the table's rows");
    var n=document.createElement("span");n.className="muted filter-count";
    box.addEventListener("input",function(){var q=box.value.toLowerCase(),shown=0;
      Array.prototype.forEach.call(t.tBodies[0].rows,function(r){var hit=!q||r.textContent.toLowerCase().indexOf(q)>=0;
        r.style.display=hit?"":"none";if(hit)shown++;});n.textContent=q?" "+shown+" shown":"";});
    t.parentNode.insertBefore(box,t);t.parentNode.insertBefore(n,t);}});
// plotly's library (4.7 MB) is loaded only once a page has a plot to draw, after the page is up:
// a script tag in the head held every page's first paint for seconds while it was parsed
var P=null,waiting=null;
function withPlotly(cb){if(P){cb(P);return;}if(waiting){waiting.push(cb);return;}
  var src=document.documentElement.dataset.plotly;if(!src)return;waiting=[cb];
  var s=document.createElement("script");s.src=src;s.onload=function(){P=window.Plotly;
    var w=waiting;waiting=[];w.forEach(function(f){f(P);});};document.head.appendChild(s);}
(function(){var plots=document.querySelectorAll("div.plot3d[data-plot]");
  if(!plots.length)return;var first=true;
  function draw(el){if(el.dataset.drawn)return;el.dataset.drawn="1";withPlotly(function(P){
    if(!el.dataset.drawn)return;var a=JSON.parse(el.dataset.plot);
    P.newPlot(el,a[0],a[1],a[2]).then(function(){el.dataset.shown="1";
      if(first){first=false;performance.mark("mvp-3d");}});});}
  // a view that leaves gives its WebGL context back at once: purged, a context lives on until it is
  // collected, and a fast scroll past 16 views made Chrome drop the oldest one still on screen
  function free(el){if(!el.dataset.drawn)return;delete el.dataset.drawn;delete el.dataset.shown;
    el.querySelectorAll("canvas").forEach(function(c){var g=null;try{g=c.getContext("webgl")||c.getContext("webgl2");}
      catch(e){}var x=g&&g.getExtension("WEBGL_lose_context");if(x)x.loseContext();});if(P)P.purge(el);}
  if(!("IntersectionObserver" in window)){plots.forEach(draw);return;}
  var io=new IntersectionObserver(function(es){es.forEach(function(e){if(e.isIntersecting)draw(e.target);
    else free(e.target);});},{rootMargin:"300px"});
  plots.forEach(function(el){io.observe(el);});})();
var lines=document.querySelectorAll("div.plot2d[data-plot]");
if(lines.length)withPlotly(function(P){Promise.all(Array.prototype.map.call(lines,function(el){
  var a=JSON.parse(el.dataset.plot);return P.newPlot(el,a[0],a[1],a[2]);})).then(function(){
  (window.mvpPlayers||[]).forEach(function(p){p.show(p.state().frame);});performance.mark("mvp-plots");
  document.documentElement.setAttribute("data-plots","1");});});
function Player(el){
  var d=JSON.parse(el.dataset.episode),self=this,timer=null,frame=0;
  var scrub=el.querySelector(".scrub"),out=el.querySelector(".readout"),play=el.querySelector('[data-act="play"]');
  var pv=el.querySelector("img.policy-view"),pc=el.querySelector(".policy-caption");
  var canv=Array.prototype.slice.call(el.querySelectorAll("canvas[data-cam]"));
  var sheets=d.cams.map(function(c){var im=new Image();im.onload=function(){self.show(frame);};im.src=c.src;return im;});
  function camRow(f){var c=0;for(var i=0;i<d.cam_frame.length;i++){if(d.cam_frame[i]<=f)c=i;}return c;}
  function mark(g,p,col,cross){if(!p||p[0]===null||p[1]===null)return;g.strokeStyle=col;g.lineWidth=2;g.beginPath();
    if(cross){g.moveTo(p[0]-4,p[1]-4);g.lineTo(p[0]+4,p[1]+4);g.moveTo(p[0]+4,p[1]-4);g.lineTo(p[0]-4,p[1]+4);}
    else{g.arc(p[0],p[1],3.5,0,2*Math.PI);}g.stroke();}
  this.show=function(f){
    frame=Math.max(0,Math.min(d.frames-1,f|0));var c=camRow(frame);scrub.value=frame;el.dataset.frame=frame;
    canv.forEach(function(cv,v){var cam=d.cams[v],im=sheets[v],g=cv.getContext("2d"),s=cam.size;
      if(!im.complete||!im.naturalWidth)return;
      g.drawImage(im,(c%cam.cols)*s,Math.floor(c/cam.cols)*s,s,s,0,0,s,s);
      mark(g,cam.gripper[c],"#00e5ff",false);mark(g,cam.target[c],"#ff00ff",true);
      var a=cam.axis&&cam.axis[c],t=cam.target[c];  // the target's approach axis: the way the fingers point
      if(a&&t&&a[0]!==null&&t[0]!==null){g.strokeStyle="#ff00ff";g.lineWidth=2;g.beginPath();g.moveTo(t[0],t[1]);
        g.lineTo(a[0],a[1]);g.stroke();}});
    var k=0;while(k<d.keyframes.length&&d.keyframes[k]<=frame)k++;
    var g=d.gripper_cm[frame]||[],w=d.words||{frame:"frame",key:"keyframe"};
    out.textContent=" "+w.frame+" "+frame+" of "+(d.frames-1)+(w.frame==="frame"?" \u00b7 camera frame "+d.cam_frame[c]:"")+
      " \u00b7 "+(k<d.keyframes.length?"next "+w.key+" "+(k+1)+" at "+w.frame+" "+d.keyframes[k]:"past the last "+w.key)+
      " \u00b7 gripper ("+g.join(", ")+") cm"+(d.open?", "+(d.open[frame]?"open":"closed"):"")+(d.notes&&d.notes[frame]?" \u00b7 "+d.notes[frame]:"");
    if(pv&&d.observations.length){var o=0;for(var i=0;i<d.observations.length;i++){if(d.observations[i].frame<=frame)o=i;}
      var ob=d.observations[o];if(pv.getAttribute("src")!==ob.src)pv.setAttribute("src",ob.src);
      pc.textContent=ob.caption||("the observation at frame "+ob.frame+", asked for keyframe "+(ob.keyframe+1)+"'s position");}
    if(P)d.plots.forEach(function(id){var p=document.getElementById(id);
      if(p&&p.layout)P.relayout(p,{"shapes[0].x0":frame,"shapes[0].x1":frame});});
    return self.state();};
  this.state=function(){var p=document.getElementById(d.plots[0]);
    return {frame:frame,camera_frame:d.cam_frame[camRow(frame)],playing:!!timer,
      cursor:p&&p.layout&&p.layout.shapes?p.layout.shapes[0].x0:null};};
  this.step=function(n){return self.show(frame+n);};
  this.key=function(n){var ks=d.keyframes,f=frame;
    if(n>0){for(var i=0;i<ks.length;i++){if(ks[i]>f)return self.show(ks[i]);}return self.show(d.frames-1);}
    for(var j=ks.length-1;j>=0;j--){if(ks[j]<f)return self.show(ks[j]);}return self.show(0);};
  this.pause=function(){if(timer){clearInterval(timer);timer=null;}play.textContent="play";return self.state();};
  this.play=function(){if(timer)return self.state();if(frame>=d.frames-1)self.show(0);play.textContent="pause";
    timer=setInterval(function(){if(frame>=d.frames-1){self.pause();}else{self.step(1);}},100);return self.state();};
  scrub.addEventListener("input",function(){self.show(+scrub.value);});
  el.querySelector(".controls").addEventListener("click",function(ev){var a=ev.target.dataset.act;
    if(a==="prev")self.step(-1);else if(a==="next")self.step(1);else if(a==="key-")self.key(-1);
    else if(a==="key+")self.key(1);else if(a==="play"){if(timer)self.pause();else self.play();}});
  el.tabIndex=0;el.addEventListener("keydown",function(ev){if(ev.key==="ArrowRight"){self.step(1);ev.preventDefault();}
    else if(ev.key==="ArrowLeft"){self.step(-1);ev.preventDefault();}
    else if(ev.key===" "){if(timer)self.pause();else self.play();ev.preventDefault();}});
  this.show(0);}
window.mvpPlayers=[];document.querySelectorAll("div.player[data-episode]").forEach(function(el){
  window.mvpPlayers.push(new Player(el));});
performance.mark("mvp-ready");document.documentElement.setAttribute("data-ready","1");})();
"""

#: the first script of every page: errors of any later script are written onto the page's root
#: element (data-js-errors), where a headless browser's DOM dump shows them
ERROR_HOOK = ("window.addEventListener('error',function(e){var d=document.documentElement;"
              "d.setAttribute('data-js-errors',(d.getAttribute('data-js-errors')||'')+'|'+e.message);});"
              "window.addEventListener('unhandledrejection',function(e){var d=document.documentElement;"
              "d.setAttribute('data-js-errors',(d.getAttribute('data-js-errors')||'')+'|'+String(e.reason));});")

PAGE = """<!doctype html>
<html lang="en"{% if plotly %} data-plotly="{{ up }}assets/plotly.min.js"{% endif %}><head><meta charset="utf-8"><meta name="viewport" content="width=device-width">
<title>{{ title }}</title>
<script>{{ hook|safe }}</script>
<link rel="stylesheet" href="{{ up }}assets/site.css">
<script src="{{ up }}assets/site.js" defer></script>
</head><body>
<nav>{% if up %}<a href="{{ up }}index.html">index</a> / {% endif %}{% if parent %}<a href="{{ parent[0] }}">{{ parent[1] }}</a> / {% endif %}{{ kind }}</nav>
<h1>{{ title }}</h1>
{{ body|safe }}
</body></html>
"""


def esc(text) -> str:
    from markupsafe import escape

    return str(escape("" if text is None else str(text)))


class SiteWriter:
    """Writes the files of a site under root, each through a fresh temporary name renamed into
    place (mvpdata.core.files), in folders that are refused when a link stands where one should
    be; keeps the size of every file written, by path relative to root."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self.sizes: dict[str, int] = {}
        self._plotly = False
        self.wants_plotly = False  # a page written loads plotly: assets() must write it

    def place(self, rel: str) -> Path:
        parts = Path(rel).parts
        if Path(rel).is_absolute() or ".." in parts:
            raise ValueError(f"{rel}: a site file must lie inside the site")
        folder = self.root
        for part in parts[:-1]:
            folder = folder / part
            if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
                raise LinkRefused(f"{folder}: is a link or a file, where the site keeps a folder; remove it")
            folder.mkdir(exist_ok=True)
        return self.root / rel

    def added(self, rel: str) -> str:
        self.sizes[rel] = (self.root / rel).stat().st_size
        return rel

    def text(self, rel: str, text: str) -> str:
        atomic_write(self.place(rel), text)
        return self.added(rel)

    def data(self, rel: str, data: bytes) -> str:
        atomic_write(self.place(rel), data)
        return self.added(rel)

    def image(self, rel: str, img) -> str:
        """A PIL image as PNG (or GIF, by rel's suffix), written without metadata."""
        write_image(img, self.place(rel))
        return self.added(rel)

    def figure(self, rel: str, fig) -> str:
        """A matplotlib figure as PNG (closed after)."""
        import matplotlib.pyplot as plt

        write_figure(fig, self.place(rel), metadata={"Software": None})
        plt.close(fig)
        return self.added(rel)

    def assets(self, plotly: bool) -> None:
        """The stylesheet, the script, and (plotly) plotly's library from the installed package."""
        self.text("assets/site.css", CSS)
        self.text("assets/site.js", JS)
        if plotly and not self._plotly:
            from plotly.offline import get_plotlyjs

            self.text("assets/plotly.min.js", get_plotlyjs())
            self._plotly = True

    def page(self, rel: str, title: str, kind: str, body: str, *, plotly: bool = False,
             parent: tuple[str, str] | None = None) -> str:
        """A page at rel: the frame around body (HTML), its nav naming the index and parent (href
        relative to rel, text), plotly's library loaded where plotly."""
        from jinja2 import Environment

        up = "../" * (len(Path(rel).parts) - 1)
        self.wants_plotly |= plotly
        html = Environment(autoescape=True).from_string(PAGE).render(title=title, kind=kind, body=body, up=up,
                                                                     plotly=plotly, hook=ERROR_HOOK, parent=parent)
        return self.text(rel, html)


def table(headers: list[str], rows: list[list], *, sortable: bool = True, classes: list[str] | None = None) -> str:
    """An HTML table; a cell is a value (escaped) or ("html", markup). classes: one per row."""
    head = "".join(f"<th>{esc(h)}</th>" for h in headers)
    body = []
    for i, row in enumerate(rows):
        cells = []
        for c in row:
            if isinstance(c, tuple) and c and c[0] == "html":
                cells.append(f"<td>{c[1]}</td>")
            elif isinstance(c, (int, float, np.integer, np.floating)) and not isinstance(c, bool):
                cells.append(f'<td class="num">{esc(_num(c))}</td>')
            else:
                cells.append(f"<td>{esc(c)}</td>")
        cls = f' class="{esc(classes[i])}"' if classes and classes[i] else ""
        body.append(f"<tr{cls}>{''.join(cells)}</tr>")
    return (f'<table{" class=sortable" if sortable else ""}><thead><tr>{head}</tr></thead>'
            f"<tbody>{''.join(body)}</tbody></table>")


def plot_text(text) -> str:
    """text as plotly may show it: plotly draws a name or label as its own markup (<a href>, <b>), so
    a value from data has its angle brackets replaced (with single guillemets) and & with +."""
    return str(text).replace("<", "\u2039").replace(">", "\u203a").replace("&", "+")


def tidy(text) -> str:
    """A message with the float32 noise of its numbers cut (`pose [0.3479999899864197, ...]` reads
    `pose [0.348, ...]`): every decimal of 5 or more places to 4 significant digits."""
    import re

    return re.sub(r"-?\d+\.\d{5,}(?:e-?\d+)?", lambda m: f"{float(m.group()):.4g}", str(text))


def _num(v) -> str:
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{float(v):.4g}"


def _rounded(v):
    """v with every float in it to 6 significant digits (a pose stored as float32 reads 0.45, not
    0.44999998807907104)."""
    if isinstance(v, float):
        return float(f"{v:.6g}")
    if isinstance(v, dict):
        return {k: _rounded(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_rounded(x) for x in v]
    return v


def pairs(d: dict) -> str:
    """A two-column table of a flat dict (nested values as compact JSON, floats rounded)."""
    rows = [[k, v if isinstance(v, (str, int, float)) and not isinstance(v, bool)
             else json.dumps(_rounded(v), sort_keys=True)] for k, v in d.items()]
    return table(["key", "value"], rows, sortable=False)


def img(src: str, alt: str, *, caption: str | None = None, width: int | None = None) -> str:
    """A lazily loaded picture (src relative to the page), with a caption."""
    w = f' width="{int(width)}"' if width else ""
    tag = f'<img loading="lazy" src="{esc(src)}" alt="{esc(alt)}"{w}>'
    return f"<figure>{tag}<figcaption>{esc(caption if caption is not None else alt)}</figcaption></figure>"


def link(href: str, text: str) -> str:
    return f'<a href="{esc(href)}">{esc(text)}</a>'


PLOT_CONFIG = {"displaylogo": False, "responsive": True, "showLink": False, "showSendToCloud": False,
               "showEditInChartStudio": False}


def _plot_div(cls: str, div_id: str, data: list, layout: dict) -> str:
    # the plot's data in an attribute, drawn by site.js (a 3D view when it scrolls into view, freed
    # when it leaves: a browser keeps about 16 WebGL contexts a page and drops the oldest, and a
    # page that drew every plot at load stalled for seconds)
    args = json.dumps([data, layout, PLOT_CONFIG], separators=(",", ":"), sort_keys=True)
    return f'<div class="{cls}" id="{esc(div_id)}" data-plot="{esc(args)}"></div>'


def scatter3d(div_id: str, xyz: np.ndarray, rgb: np.ndarray, *, most: int = 1500, seed: int = 0,
              extra: list[dict] | None = None) -> str:
    """An interactive 3D view of coloured points (plotly's Scatter3d, drawn by the site's copy of
    plotly when it scrolls into view, freed when it leaves): at most `most` points, drawn evenly (a
    seeded choice), coordinates rounded to 0.1 mm, on a grey that shows light and dark points, the
    camera framed on the points' bounds (each axis padded by 8% of the largest extent, so that
    nothing is cut off). xyz (N, 3) metres, rgb (N, 3) uint8; extra: more plotly traces (a path,
    keyframes) drawn with the points and inside the framing. -> the div."""
    xyz, rgb = np.asarray(xyz, np.float64), np.asarray(rgb, np.uint8)
    if len(xyz) > most:
        keep = np.sort(np.random.default_rng(seed).choice(len(xyz), most, replace=False))
        xyz, rgb = xyz[keep], rgb[keep]
    data = [{"type": "scatter3d", "mode": "markers", "x": np.round(xyz[:, 0], 4).tolist(),
             "y": np.round(xyz[:, 1], 4).tolist(), "z": np.round(xyz[:, 2], 4).tolist(), "hoverinfo": "none",
             "name": "points", "marker": {"size": 2, "color": [f"rgb({r},{g},{b})" for r, g, b in rgb.tolist()]}}]
    data += extra or []
    every = [xyz] + [np.array([t["x"], t["y"], t["z"]], np.float64).T for t in extra or []]
    every = np.concatenate([e for e in every if e.size]) if any(e.size for e in every) else np.zeros((1, 3))
    lo, hi = np.nanmin(every, axis=0), np.nanmax(every, axis=0)
    pad = 0.08 * max(float((hi - lo).max()), 1e-3)
    axes = {}
    for k, name in enumerate("xyz"):
        axes[f"{name}axis"] = {"title": {"text": f"{name} (m)"}, "range": [round(float(lo[k] - pad), 4),
                                                                         round(float(hi[k] + pad), 4)],
                               "backgroundcolor": "#5b6270", "gridcolor": "#7a8190", "showbackground": True,
                               "color": "#eee"}
    layout = {"margin": {"l": 0, "r": 0, "t": 0, "b": 0}, "showlegend": bool(extra), "paper_bgcolor": "#5b6270",
              "legend": {"font": {"color": "#eee"}},
              "scene": {"aspectmode": "data", "bgcolor": "#5b6270", "camera": {"eye": {"x": 1.5, "y": 1.5, "z": 1.1}},
                        **axes}}
    return _plot_div("plot3d", div_id, data, layout)


def plot2d(div_id: str, traces: list[dict], title: str, *, x_title: str = "", y_log: bool = False,
           shapes: list[dict] | None = None, cursor: bool = False, y_range: tuple[float, float] | None = None) -> str:
    """An interactive line chart (plotly's scatter traces, SVG: no WebGL context), hover and zoom,
    with a legend; cursor: the first shape is a line at x = 0 that the episode player moves.
    traces: plotly scatter traces, their numbers already rounded. -> the div."""
    line = [{"type": "line", "x0": 0, "x1": 0, "yref": "paper", "y0": 0, "y1": 1,
             "line": {"color": "#e53935", "width": 2}}] if cursor else []
    layout = {"title": {"text": title, "font": {"size": 13}}, "margin": {"l": 50, "r": 10, "t": 30, "b": 35},
              "xaxis": {"title": {"text": x_title}}, "yaxis": {"type": "log" if y_log else "linear", "rangemode": "tozero"
                                                                if not y_log else "normal"},
              "legend": {"font": {"size": 10}}, "hovermode": "x unified", "shapes": line + list(shapes or [])}
    if y_range is not None:
        layout["yaxis"]["range"] = [float(y_range[0]), float(y_range[1])]
    return _plot_div("plot2d", div_id, [{"type": "scatter", **t} for t in traces], layout)


def markdown(text: str) -> str:
    """Markdown (a study report's tables and notes) as HTML, by markdown-it (CommonMark and tables).
    Its text comes from data (a study's `about`, labels, task names), so nothing in it becomes
    markup that acts: raw HTML is escaped, and links, images, autolinks and link references are
    left as the text they are written as (a page names no outside URL and loads nothing)."""
    from markdown_it import MarkdownIt

    md = MarkdownIt("commonmark", {"html": False}).enable("table")
    md.disable(["link", "image", "autolink", "reference", "html_inline", "html_block"])
    return md.render(text).replace("<table>", '<table class="sortable">')  # the site's tables sort


def slug(text: str) -> str:
    """A file-name-safe form of text, one to one: ASCII letters, digits, '-', '_' and '.' kept,
    every other character (and a leading '.') written as ~hex~, so that two names ('a' and 'a.',
    'a b' and 'a-b') never share a file. A long name keeps its first 80 characters and a hash of
    the whole."""
    import hashlib

    out = "".join(c if c.isascii() and (c.isalnum() or c in "-_.") else f"~{ord(c):x}~" for c in str(text))
    if out.startswith("."):
        out = "~2e~" + out[1:]
    if len(out) > 120:
        out = out[:80] + "~" + hashlib.sha256(str(text).encode()).hexdigest()[:24]
    return out or "~"


def relative(target: str, page: str) -> str:
    """The href from page (relative to the site) to target (relative to the site)."""
    return os.path.relpath(target, os.path.dirname(page) or ".")
