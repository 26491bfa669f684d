"""What the studio changes in viser's page as it is served, and the request hook that does it (with the
token's gate, token.py, when one is asked for).

    with hooked(lambda inner: rewritten(inner)) as made:   # while the viser server is made
        server = viser.ViserServer(...)
    if not made: ...            # viser no longer serves through websockets' serve: nothing was hooked

viser's page (three.js under react-three-fiber) asks for a WebGL context with antialiasing (4×
multisampling). Under SwiftShader, the software WebGL of a browser without a GPU (the headless
browser's here), that halved the frames the page could draw: every pixel rasterised four times and
the samples resolved each frame (docs/studio.md, Benchmark: 100 → 37 ms of browser CPU a frame). viser
takes no renderer options, so every HTML page it serves gets a script at the start of its head, run
before viser's own, that asks WebGL for a context without antialiasing (`ANTIALIAS_OFF`). The edges
of the figure's solids are a little jagged; nothing else changes.

viser's scene also holds a plane for a background image, in front of the camera and covering the
whole view, drawn every frame whether an image is set or not: its fragment shader discards every
pixel when none is (and writes the depth of each when one is). The studio sets none; under
SwiftShader that plane cost about 20 of the page's 41 ms of GPU process time a frame (docs/studio.md,
Benchmark). `BACKGROUND_OFF`, a second script, makes the plane drawn only while viser has an image
for it: once the page's scene exists (viser's `window.__viserMutable`, the object it exposes for
its browser tests), the mesh carrying viser's background material has its `visible` read from that
material's own `enabled` uniform (a plane mounted again is found again; without that object the
script does nothing).
"""

from __future__ import annotations

import dataclasses
import functools
import gzip
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import websockets.asyncio.server as ws_server

#: run before the page's own scripts: every WebGL context asked for is made without antialiasing
ANTIALIAS_OFF = (
    "<script>(() => { const get = HTMLCanvasElement.prototype.getContext;"
    " HTMLCanvasElement.prototype.getContext = function (kind, options) {"
    " if (kind === 'webgl2' || kind === 'webgl' || kind === 'experimental-webgl')"
    " options = Object.assign({}, options || {}, {antialias: false});"
    " return get.call(this, kind, options); }; })();</script>")

#: run with it: viser's background-image plane drawn only while it has an image (every 250 ms, the
#: scene's meshes looked through for a plane not yet seen: a few dozen objects)
BACKGROUND_OFF = (
    "<script>setInterval(() => { const m = window.__viserMutable;"
    " if (!m || !m.scene || !m.backgroundMaterial) return; const mat = m.backgroundMaterial;"
    " m.scene.traverse(o => { if (o.material === mat && !o.__podaBackground) { o.__podaBackground = true;"
    " Object.defineProperty(o, 'visible', {configurable: true,"
    " get: () => Boolean(mat.uniforms.enabled.value), set: () => {}}); } }); }, 250);</script>")
#: what the studio puts at the start of every HTML page it serves
SCRIPTS = ANTIALIAS_OFF + BACKGROUND_OFF

Hook = Callable[[Any, Any], Any]


def inject(html: bytes, script: str = SCRIPTS) -> bytes:
    """`html` with `script` right after its `<head>` (unchanged when it has none)."""
    at = html.find(b"<head>")
    if at < 0:
        return html
    at += len(b"<head>")
    return html[:at] + script.encode() + html[at:]


def rewritten(inner: Hook | None) -> Hook:
    """A websockets `process_request` hook: `inner`'s answer (viser's files; None lets a websocket
    handshake go on), an HTML page with `SCRIPTS` injected (gzip kept when it was)."""
    def process_request(connection: Any, request: Any) -> Any:
        response = inner(connection, request) if inner is not None else None
        if response is None or not str(response.headers.get("Content-Type", "")).startswith("text/html"):
            return response
        body = _injected(response.body, response.headers.get("Content-Encoding") == "gzip")
        headers = response.headers.copy()
        del headers["Content-Length"]
        headers["Content-Length"] = str(len(body))
        return dataclasses.replace(response, headers=headers, body=body)
    return process_request


@functools.lru_cache(maxsize=4)
def _injected(body: bytes, zipped: bool) -> bytes:
    """`body` (gzipped when `zipped`) injected, zipped again the same (made once: viser's page is 0.8 MB)."""
    html = inject(gzip.decompress(body) if zipped else body)
    return gzip.compress(html) if zipped else html


@contextmanager
def hooked(wrap: Callable[[Hook | None], Hook]) -> Iterator[list[bool]]:
    """While in it, a websockets server made through `websockets.asyncio.server.serve` (viser's) answers
    its requests through `wrap(the hook viser gives)`; the list yielded is empty at the end if none
    was made so."""
    serve = ws_server.serve
    made: list[bool] = []

    def hooked_serve(handler: Any, *args: Any, process_request: Any = None, **kwargs: Any) -> Any:
        made.append(True)
        return serve(handler, *args, process_request=wrap(process_request), **kwargs)

    ws_server.serve = hooked_serve  # type: ignore[assignment,misc]
    try:
        yield made
    finally:
        ws_server.serve = serve  # type: ignore[misc]
