"""The page a browser loads: viser's client with a small script of ours added.

The script gives every slider an accessible name equal to its label (the parameter name, e.g.
`aria-label="c.GLU"`), so keyboard and screen-reader users (and tests) can find it, and keeps arrow
keys pressed on a focused slider from also moving the 3D camera (viser's camera listens on the
document and does not treat a slider thumb as a form field).
"""
from __future__ import annotations

import functools
import gzip
from pathlib import Path

SCRIPT = r"""
<script>
(() => {
  const MOVE_KEYS = new Set(["ArrowLeft", "ArrowRight", "ArrowUp", "ArrowDown", "PageUp", "PageDown",
                             "Home", "End", "KeyW", "KeyA", "KeyS", "KeyD", "KeyQ", "KeyE"]);
  function labelOf(el) {
    const root = el.closest("[id]");
    if (!root) return null;
    const label = document.querySelector(`label[for="${CSS.escape(root.id)}"]`);
    return label ? label.textContent.trim() : null;
  }
  function name() {
    for (const thumb of document.querySelectorAll('[role="slider"]')) {
      const text = labelOf(thumb);
      if (text && thumb.getAttribute("aria-label") !== text) thumb.setAttribute("aria-label", text);
    }
  }
  let queued = false;
  new MutationObserver(() => {
    if (!queued) { queued = true; requestAnimationFrame(() => { queued = false; name(); }); }
  }).observe(document.documentElement, {childList: true, subtree: true});
  function guardKeys() {
    const root = document.getElementById("root");
    if (!root) { setTimeout(guardKeys, 50); return; }
    // on the React root: React's own handlers (at this node) still run, the camera's (document) do not
    const stop = (e) => {
      const t = e.target;
      if (MOVE_KEYS.has(e.code) && t && t.closest && t.closest('[role="slider"], input, textarea, select'))
        e.stopPropagation();
    };
    root.addEventListener("keydown", stop);
    root.addEventListener("keyup", stop);
  }
  guardKeys();
  document.addEventListener("DOMContentLoaded", name);
})();
</script>
"""


@functools.lru_cache(maxsize=1)
def page_html() -> bytes:
    """viser's index.html with SCRIPT before </body>."""
    import viser

    html = (Path(viser.__file__).resolve().parent / "client" / "build" / "index.html").read_text("utf-8")
    i = html.rfind("</body>")
    html = html[:i] + SCRIPT + html[i:] if i >= 0 else html + SCRIPT
    return html.encode("utf-8")


@functools.lru_cache(maxsize=1)
def page_html_gzip() -> bytes:
    return gzip.compress(page_html())
