"""Opens a report page in a real headless browser (Debian's chromium) and says what the page did: script
errors, console errors, and every image with whether it loaded."""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

PROBE_HEAD = """<script>
window.__errors = [];
window.addEventListener('error', e => window.__errors.push(
  e.target && e.target.tagName ? 'failed to load ' + e.target.tagName : String(e.message)), true);
const __consoleError = console.error;
console.error = (...a) => { window.__errors.push('console.error: ' + a.join(' ')); __consoleError(...a); };
</script>"""

PROBE_TAIL = """<pre id="__probe"></pre><script>
window.addEventListener('load', () => {
  const images = [...document.images].map(i => ({ok: i.complete && i.naturalWidth > 0, width: i.naturalWidth}));
  document.getElementById('__probe').textContent = JSON.stringify({errors: window.__errors, images,
    title: document.title, text_length: document.body.innerText.length});
});
</script>"""


def browser() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def open_page(page: Path, timeout_s: float = 120.0) -> dict:
    """{errors, images: [{ok, width}], title, text_length, console}: the page as chromium loaded it."""
    exe = browser()
    if exe is None:
        raise FileNotFoundError("chromium is not installed (scripts/test.sh installs it)")
    text = page.read_text()
    text = text.replace("<head>", "<head>" + PROBE_HEAD, 1).replace("</body>", PROBE_TAIL + "</body>", 1)
    with tempfile.TemporaryDirectory() as tmp:
        probe = Path(tmp) / page.name
        probe.write_text(text)
        run = subprocess.run([exe, "--headless=new", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr",
                              "--v=0", "--virtual-time-budget=10000", f"--user-data-dir={tmp}/profile",
                              "--dump-dom", probe.as_uri()], capture_output=True, text=True, timeout=timeout_s)
    found = re.search(r'<pre id="__probe">(.*?)</pre>', run.stdout, re.S)
    if not found or not found.group(1).strip():
        raise RuntimeError(f"the page did not finish loading in chromium (exit {run.returncode}): "
                           f"{run.stderr[-2000:]}")
    result = json.loads(html.unescape(found.group(1)))
    result["console"] = [line for line in run.stderr.splitlines() if "CONSOLE" in line]
    return result
