"""A results page that opens offline from disk: the report's tables, one row per frame (its
picture, category, visibility, Chamfer; sortable by any column), and an interactive 3D view of
the frame clicked, loaded from its glTF scene (viz/scene_glb.py).

A page opened as a file (file://) may not fetch neighbouring files or ES modules, so
everything is inside index.html: three.js (vendored under viz/web/, gzipped; VENDORED.json gives
the version and hashes), the frames' pictures as PNG data URIs and their GLB scenes as base64.
``index.html#frame=I`` opens frame I's 3D view on load, so a view can be linked to.

The page records what happened, for people and for tests: ``<body data-status>`` is
``ready`` once the table is built, ``rendered <n> meshes`` once a scene is drawn, and
``data-errors`` lists every script error and console.error message.
"""

from __future__ import annotations

import base64
import gzip
import html
import json
import re
from importlib import resources
from typing import NamedTuple, Sequence

VENDORED_SCRIPTS = ("three.min.js", "GLTFLoader.js", "OrbitControls.js")
"""viz/web/ files inlined in this order (the loader and the controls extend the THREE global)."""

BACKGROUND = "#f4f4f0"
"""The 3D view's clear colour (a test reads the canvas against it)."""


class FrameRow(NamedTuple):
    """One frame of the table.

    index: the frame's index in its split. picture: PNG bytes (the image with the boxes and the
    body drawn over it). values: column -> number or text (category, visibility, Chamfer cm ...),
    in display order. scene: the frame's GLB bytes, or None when it has no reconstruction.
    """

    index: int
    picture: bytes
    values: dict
    scene: bytes | None


def frame_picture(item: dict, image, K, gt_box: tuple, height: int = 96) -> bytes:
    """PNG bytes of a frame's image with the reconstructed body rendered over it and the boxes
    drawn (the box the object was decoded in: orange; the GT box: green), ``height`` pixels.

    Args:
        item: a frame item of evaluation.frame_scores.frame_items. image: (H, W, 3) uint8 RGB.
        K: (3, 3) intrinsics, pixels. gt_box: (centre, dims, R) of the GT object box.
    """
    import cv2
    import numpy as np

    from hoi_pipeline.data.render import Material, SceneMesh
    from hoi_pipeline.geometry.boxes import box_corners
    from hoi_pipeline.viz import drawing
    from hoi_pipeline.viz.reconstruction_figures import overlay_meshes

    body = SceneMesh(np.asarray(item["pred_body"], np.float64), item["pred_body_faces"], 1,
                     Material(colour=(0.25, 0.45, 0.85)))
    pic = overlay_meshes(image, K, [body])
    for box, colour in ((gt_box, (90, 190, 90)), (item["box"], (230, 115, 40))):
        pic = drawing.draw_box(pic, box_corners(*(np.asarray(b, np.float64) for b in box)), K, colour)
    scale = height / pic.shape[0]
    small = cv2.resize(pic, (round(pic.shape[1] * scale), height), interpolation=cv2.INTER_AREA)
    return cv2.imencode(".png", cv2.cvtColor(small, cv2.COLOR_RGB2BGR))[1].tobytes()


def markdown_to_html(text: str) -> str:
    """The subset of Markdown that report.md uses: ``#`` headings, pipe tables, paragraphs,
    ``**bold**`` and ```code```. Everything is HTML-escaped first."""
    def inline(s: str) -> str:
        s = html.escape(s)
        s = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", s)
        return re.sub(r"`(.+?)`", r"<code>\1</code>", s)

    out, table, paragraph = [], [], []

    def flush():
        if table:
            rows = [[c.strip() for c in line.strip().strip("|").split("|")] for line in table
                    if not re.fullmatch(r"\|?[\s:|-]+\|?", line.strip())]
            head, body = rows[0], rows[1:]
            out.append("<table class='report'><tr>" + "".join(f"<th>{inline(c)}</th>" for c in head) + "</tr>"
                       + "".join("<tr>" + "".join(f"<td>{inline(c)}</td>" for c in r) + "</tr>" for r in body)
                       + "</table>")
            table.clear()
        if paragraph:
            out.append(f"<p>{inline(' '.join(paragraph))}</p>")
            paragraph.clear()

    for line in text.splitlines():
        heading = re.match(r"^(#{1,4})\s+(.*)$", line)
        if line.lstrip().startswith("|"):
            if paragraph:
                flush()
            table.append(line)
        elif heading:
            flush()
            level = len(heading.group(1))
            out.append(f"<h{level}>{inline(heading.group(2))}</h{level}>")
        elif not line.strip():
            flush()
        else:
            if table:
                flush()
            paragraph.append(line.strip())
    flush()
    return "\n".join(out)


def _vendored_js() -> str:
    """The vendored scripts, stored gzipped under viz/web/ (VENDORED.json has both hashes)."""
    web = resources.files("hoi_pipeline.viz") / "web"
    return "\n".join(gzip.decompress((web / f"{name}.gz").read_bytes()).decode("utf-8") for name in VENDORED_SCRIPTS)


def _cell(value) -> str:
    if isinstance(value, float):
        return "" if value != value else f"{value:.2f}"  # NaN: an empty cell
    return html.escape(str(value))


def results_page(title: str, report_markdown: str, rows: Sequence[FrameRow]) -> str:
    """The whole self-contained page (module docstring) as one HTML string."""
    columns = list(rows[0].values) if rows else []
    head = "<th data-col='0'>frame</th>" + "".join(
        f"<th data-col='{i + 1}'>{html.escape(c)}</th>" for i, c in enumerate(columns)) + "<th>picture</th>"
    body = []
    for row in rows:
        cells = "".join(f"<td data-v='{html.escape(str(row.values[c]))}'>{_cell(row.values[c])}</td>" for c in columns)
        picture = base64.b64encode(row.picture).decode()
        body.append(f"<tr data-frame='{row.index}'><td data-v='{row.index}'>{row.index}</td>{cells}"
                    f"<td><img src='data:image/png;base64,{picture}' alt='frame {row.index}'></td></tr>")
    scenes = {str(r.index): base64.b64encode(r.scene).decode() for r in rows if r.scene is not None}
    return _TEMPLATE.format(
        title=html.escape(title), background=BACKGROUND, report=markdown_to_html(report_markdown),
        head=head, body="\n".join(body), three=_vendored_js(), scenes=json.dumps(scenes))


_TEMPLATE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ font-family: sans-serif; margin: 1em; display: grid; grid-template-columns: minmax(0, 1fr) 48%; gap: 1em; }}
#left {{ overflow: auto; max-height: 95vh; }}
table {{ border-collapse: collapse; font-size: 13px; margin-bottom: 1em; }}
td, th {{ border: 1px solid #ccc; padding: 2px 6px; }}
#frames th {{ cursor: pointer; background: #eee; }}
#frames tr[data-frame] {{ cursor: pointer; }}
#frames tr.selected {{ background: #ffe9b3; }}
#frames img {{ height: 72px; }}
#view {{ position: sticky; top: 0; height: 90vh; }}
#canvas {{ width: 100%; height: 80vh; display: block; background: {background}; }}
</style></head>
<body data-status="loading" data-errors="">
<div id="left"><h1>{title}</h1>{report}
<h2>Frames</h2><p>Click a column to sort, a frame to open its 3D view (drag to turn, scroll to zoom).</p>
<table id="frames"><thead><tr>{head}</tr></thead><tbody>
{body}
</tbody></table></div>
<div id="view"><div id="caption">no frame selected</div><canvas id="canvas"></canvas>
<div>grey: GT body, blue: reconstructed body, green: GT object and box, orange: reconstructed object and predicted box</div></div>
<script>
(function () {{
  var errors = [];
  function note(message) {{ errors.push(String(message)); document.body.dataset.errors = errors.join(' | '); }}
  window.addEventListener('error', function (e) {{ note(e.message); }});
  var consoleError = console.error;
  console.error = function () {{ note(Array.prototype.join.call(arguments, ' ')); consoleError.apply(console, arguments); }};
}})();
</script>
<script>{three}</script>
<script>
var SCENES = {scenes};
(function () {{
  var canvas = document.getElementById('canvas');
  var renderer = new THREE.WebGLRenderer({{canvas: canvas, antialias: true, preserveDrawingBuffer: true}});
  var scene = new THREE.Scene();
  scene.background = new THREE.Color('{background}');
  scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 1.0));
  var sun = new THREE.DirectionalLight(0xffffff, 0.8); sun.position.set(1, 2, 3); scene.add(sun);
  var camera = new THREE.PerspectiveCamera(45, 1, 0.01, 100);
  var controls = new THREE.OrbitControls(camera, canvas);
  var current = null;
  function resize() {{
    var w = canvas.clientWidth, h = canvas.clientHeight;
    renderer.setSize(w, h, false); camera.aspect = w / h; camera.updateProjectionMatrix();
  }}
  function draw() {{ resize(); renderer.render(scene, camera); }}
  controls.addEventListener('change', draw);
  window.addEventListener('resize', draw);
  function bytes(b64) {{
    var s = atob(b64), a = new Uint8Array(s.length);
    for (var i = 0; i < s.length; i++) a[i] = s.charCodeAt(i);
    return a.buffer;
  }}
  function open(frame) {{
    document.querySelectorAll('#frames tr.selected').forEach(function (r) {{ r.classList.remove('selected'); }});
    var row = document.querySelector('#frames tr[data-frame="' + frame + '"]');
    if (row) row.classList.add('selected');
    if (!(frame in SCENES)) {{ document.getElementById('caption').textContent = 'frame ' + frame + ': no reconstruction'; return; }}
    new THREE.GLTFLoader().parse(bytes(SCENES[frame]), '', function (gltf) {{
      if (current) scene.remove(current);
      current = gltf.scene; scene.add(current);
      // framed on the meshes (not the camera's frustum), seen from where the photo was taken
      // (the scene's origin) a little closer: the view opens as the image, then orbits
      var box = new THREE.Box3(), meshes = 0;
      current.updateMatrixWorld(true);
      current.traverse(function (o) {{ if (o.isMesh) {{ meshes++; box.expandByObject(o); }} }});
      if (box.isEmpty()) box.setFromObject(current);
      var centre = box.getCenter(new THREE.Vector3());
      camera.position.copy(centre).multiplyScalar(0.4);
      controls.target.copy(centre); controls.update(); draw();
      document.getElementById('caption').textContent = 'frame ' + frame;
      document.body.dataset.status = 'rendered ' + meshes + ' meshes';
    }}, function (e) {{ console.error('frame ' + frame + ': ' + e); }});
  }}
  document.querySelectorAll('#frames tr[data-frame]').forEach(function (r) {{
    r.addEventListener('click', function () {{ location.hash = 'frame=' + r.dataset.frame; }});
  }});
  document.querySelectorAll('#frames th[data-col]').forEach(function (th) {{
    th.addEventListener('click', function () {{
      var col = +th.dataset.col, tbody = document.querySelector('#frames tbody');
      var up = th.dataset.order !== 'up'; th.dataset.order = up ? 'up' : 'down';
      var rows = Array.prototype.slice.call(tbody.rows);
      rows.sort(function (a, b) {{
        var x = a.cells[col].dataset.v, y = b.cells[col].dataset.v, nx = parseFloat(x), ny = parseFloat(y);
        var d = (isNaN(nx) || isNaN(ny)) ? String(x).localeCompare(String(y)) : nx - ny;
        return up ? d : -d;
      }});
      rows.forEach(function (r) {{ tbody.appendChild(r); }});
    }});
  }});
  function fromHash() {{ var m = /frame=(\\d+)/.exec(location.hash); if (m) open(m[1]); }}
  window.addEventListener('hashchange', fromHash);
  draw();
  document.body.dataset.status = 'ready';
  fromHash();
}})();
</script>
</body></html>
"""
