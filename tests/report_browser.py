"""Looking at an HTML report as a person does: headless Chromium (Debian's ``chromium``) renders
it, runs its JavaScript, takes a screenshot and reports what it shows.

- :func:`outside_references`: every ``src``/``href``/``url(...)`` of the file (and of the HTML
  files it embeds as data URIs) that points outside it: anything but ``data:``, ``blob:``,
  ``#anchor`` and ``javascript:``.
- :func:`browser_check`: the page after its scripts ran: which heading and view are visible,
  whether the rule graph is, and for every image (those in the page and every figure the
  report embeds, one of them shown through the report's own viewer) whether the browser
  decoded it.
- :func:`find_chromium` / :func:`ensure_chromium`: the browser, installed with apt-get when
  missing (root only).
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import re
import shutil
import subprocess
import tempfile
from html.parser import HTMLParser
from pathlib import Path

INSIDE = re.compile(r"^\s*(data:|blob:|#|javascript:)", re.I)
URL_IN_CSS = re.compile(r"url\(\s*['\"]?([^'\")]+)", re.I)
CHECK_ID = "vprscale-browser-check"


class _References(HTMLParser):
    """Collects ``(tag, attribute, value)`` of every src/href/srcset/poster/data attribute and
    every ``url(...)`` of inline styles and <style> elements."""

    ATTRIBUTES = {"src", "href", "srcset", "poster", "data", "action", "formaction"}

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.found: list[tuple[str, str, str]] = []
        self._in_style = False

    def handle_starttag(self, tag, attrs):
        for name, value in attrs:
            if value is None:
                continue
            if name in self.ATTRIBUTES:
                self.found.append((tag, name, value))
            elif name == "style":
                self.found += [(tag, "style url()", u) for u in URL_IN_CSS.findall(value)]
        self._in_style = tag == "style"

    def handle_endtag(self, tag):
        if tag == "style":
            self._in_style = False

    def handle_data(self, data):
        if self._in_style:
            self.found += [("style", "url()", u) for u in URL_IN_CSS.findall(data)]


def embedded_results(html: str) -> dict:
    """A Snakemake report's ``var results = {...}`` (path -> record with ``data_uri``), or {}."""
    match = re.search(r"var results = (\{.*?\});\n", html, re.S)
    return json.loads(match.group(1)) if match else {}


def _decode_data_uri(uri: str) -> tuple[str, bytes]:
    head, _, payload = uri.partition(",")
    mime = head[5:].split(";")[0]
    data = base64.b64decode(payload) if ";base64" in head else payload.encode()
    return mime, data


def outside_references(html: str, where: str = "the page") -> list[str]:
    """Every reference of ``html`` to something outside it, as ``'<where>: <tag> <attr>=<value>'``;
    the HTML results a Snakemake report embeds (``text/html`` data URIs) are read too."""
    parser = _References()
    parser.feed(html)
    bad = [
        f"{where}: <{tag}> {attr}={value[:120]!r}"
        for tag, attr, value in parser.found
        if not INSIDE.match(value)
    ]
    for path, record in embedded_results(html).items():
        uri = record.get("data_uri", "")
        if not uri.startswith("data:"):
            bad.append(f"{where}: result {path} is not embedded (data_uri={uri[:80]!r})")
        elif uri.startswith("data:text/html"):
            bad += outside_references(_decode_data_uri(uri)[1].decode(), f"embedded {path}")
    return bad


# Runs after the page's own scripts: records what is visible, then probes every image (those in
# the page, and every figure of `results`, one of them shown through the report's viewer).
_PROBE = """
<script>
(function () {
  function probe(src) {
    return new Promise(function (done) {
      var img = new Image();
      img.onload = function () { done(img.naturalWidth); };
      img.onerror = function () { done(0); };
      img.src = src;
    });
  }
  function settle(img) {
    if (img.complete) return Promise.resolve(img.naturalWidth);
    return new Promise(function (done) {
      img.addEventListener("load", function () { done(img.naturalWidth); });
      img.addEventListener("error", function () { done(0); });
    });
  }
  function visible(el) {
    var r = el.getBoundingClientRect();
    return r.width > 0 && r.height > 0 && r.top < window.innerHeight && r.bottom > 0;
  }
  async function check() {
    var out = {headings: [], rulegraph_visible: false, images: [], figures: {}, viewer: null,
               fetched: []};
    document.querySelectorAll("h1, h2").forEach(function (h) {
      if (visible(h)) out.headings.push(h.textContent.trim());
    });
    var graph = document.getElementById("rulegraph");
    out.rulegraph_visible = !!(graph && visible(graph));
    var imgs = Array.from(document.images);
    for (var i = 0; i < imgs.length; i++) {
      var src = (imgs[i].getAttribute("src") || "").slice(0, 120);
      out.images.push({src: src, width: await settle(imgs[i])});
    }
    if (typeof results !== "undefined") {
      var first = null;
      for (var [path, rec] of Object.entries(results)) {
        if (/^data:image\\//.test(rec.data_uri || "")) {
          out.figures[path] = await probe(rec.data_uri);
          if (first === null) first = rec.data_uri;
        }
      }
      if (first !== null && typeof app !== "undefined") {
        app.setView({content: "img", contentPath: first});
        await new Promise(function (done) { setTimeout(done, 300); });
        var shown = Array.from(document.querySelectorAll("#app img")).find(function (img) {
          return img.getAttribute("src") === first;
        });
        out.viewer = shown ? {src: (shown.getAttribute("src") || "").slice(0, 30),
                              width: await settle(shown)} : {src: "", width: 0};
      }
    }
    out.fetched = performance.getEntriesByType("resource").map(function (entry) {
      return entry.name;
    }).filter(function (name) { return !/^(data|blob):/.test(name); });
    var pre = document.createElement("pre");
    pre.id = "CHECK_ID";
    pre.textContent = JSON.stringify(out);
    document.body.appendChild(pre);
  }
  window.addEventListener("load", function () { setTimeout(check, 500); });
})();
</script>
""".replace("CHECK_ID", CHECK_ID)


def find_chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def ensure_chromium() -> tuple[str | None, str]:
    """``(path, "")`` of a Chromium, installed with ``apt-get`` (``update`` once, then
    ``install -y chromium``) under a lock when missing; ``(None, reason)`` when it cannot be."""
    path = find_chromium()
    if path:
        return path, ""
    if os.geteuid() != 0 or not shutil.which("apt-get"):
        return None, "chromium is not installed, and apt-get cannot install it (not root / no apt)"
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    with open(Path(tempfile.gettempdir()) / "vprscale-chromium-install.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # one installer at a time (pytest-xdist workers)
        if not find_chromium():
            for cmd in (["apt-get", "update"], ["apt-get", "install", "-y", "chromium"]):
                proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1200)
                if proc.returncode != 0:
                    tail = (proc.stdout + proc.stderr).strip().splitlines()[-3:]
                    return None, f"`{' '.join(cmd)}` failed ({proc.returncode}): {' | '.join(tail)}"
    path = find_chromium()
    return (path, "") if path else (None, "apt-get installed chromium but no binary is on PATH")


def _chromium(chromium: str, page: Path, *args: str, timeout: int = 180) -> str:
    with tempfile.TemporaryDirectory(prefix="vprscale-chromium-") as profile:
        cmd = [
            chromium,
            "--headless",
            "--no-sandbox",  # as root
            "--disable-gpu",
            "--hide-scrollbars",
            "--no-first-run",
            "--host-resolver-rules=MAP * ~NOTFOUND",  # no name resolves: nothing leaves
            f"--user-data-dir={profile}",
            *args,
            page.resolve().as_uri(),
        ]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return proc.stdout


def screenshot(chromium: str, page: Path, png: Path, size=(1400, 1000)) -> Path:
    """The page as a window of ``size`` shows it once its scripts ran."""
    _chromium(
        chromium,
        page,
        f"--window-size={size[0]},{size[1]}",
        "--virtual-time-budget=10000",
        f"--screenshot={png}",
    )
    if not png.is_file():
        raise RuntimeError(f"chromium wrote no screenshot {png}")
    return png


def browser_check(chromium: str, page: Path, workdir: Path, size=(1400, 1000)) -> dict:
    """What a reader sees of ``page`` (see the module): a copy with the probe script appended is
    rendered with a virtual-time budget and its DOM read back."""
    html = page.read_text()
    probed = workdir / f"{page.stem}.probed.html"
    at = html.rfind("</body>")
    probed.write_text(html[:at] + _PROBE + html[at:] if at >= 0 else html + _PROBE)
    dom = _chromium(
        chromium,
        probed,
        f"--window-size={size[0]},{size[1]}",
        "--virtual-time-budget=15000",
        "--dump-dom",
    )
    match = re.search(rf'<pre id="{CHECK_ID}">(.*?)</pre>', dom, re.S)
    if not match:
        raise RuntimeError(f"the probe of {page} did not finish within the virtual-time budget")
    from html import unescape

    return json.loads(unescape(match.group(1)))


def problems(check: dict) -> list[str]:
    """What :func:`browser_check` found wrong: an image the browser could not decode or whose
    source is not inside the file, a figure the report's viewer did not show, anything the page
    fetched from outside the file while its scripts ran."""
    out = []
    for img in check["images"]:
        if not INSIDE.match(img["src"]) or img["src"].startswith(("#", "javascript:")):
            out.append(f"<img> src={img['src'][:80]!r} is not data: or blob:")
        if not img["width"]:
            out.append(f"<img> src={img['src'][:80]!r} did not load")
    out += [f"figure {path} did not load" for path, width in check["figures"].items() if not width]
    out += [f"the page fetched {url[:120]!r}, outside the file" for url in check["fetched"]]
    viewer = check.get("viewer")
    if viewer is not None and not viewer["width"]:
        out.append(f"the report's viewer showed no figure (img src {viewer['src']!r})")
    return out
