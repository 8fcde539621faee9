"""
A real headless Chromium driven over the DevTools protocol, for the tests of web pages.

:class:`HeadlessChromium` starts Debian's ``chromium`` with a fresh user data directory and no
network services of its own, opens one page and takes PNG screenshots of it (``Page.navigate``,
``Page.captureScreenshot``), speaking the protocol over a WebSocket (``websockets``).
"""

import base64
import json
import re
import shutil
import subprocess
import tempfile
import time
import urllib.request

FLAGS = ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
         '--disable-background-networking', '--disable-component-update', '--disable-sync',
         # WebGL on the CPU (SwiftShader): headless, without a GPU, a page's 3D canvas
         # renders only with this opt-in (the automatic fallback is gone).
         '--use-angle=swiftshader', '--enable-unsafe-swiftshader']


def chromium_path():
    """Return the Chromium executable, or None."""
    for name in ('chromium', 'chromium-browser'):
        path = shutil.which(name)
        if path:
            return path
    return None


class HeadlessChromium:
    """One headless Chromium process with one page; :meth:`close` ends it."""

    def __init__(self, width=1200, height=900, timeout=60.0):
        """Start Chromium and connect to its first page."""
        from websockets.sync.client import connect
        self.user_data = tempfile.mkdtemp(prefix='hedra-chromium-')
        self.proc = subprocess.Popen(
            [chromium_path()] + FLAGS + [f'--user-data-dir={self.user_data}',
                                         f'--window-size={width},{height}',
                                         '--remote-debugging-port=0', 'about:blank'],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        port = self._devtools_port(timeout)
        deadline = time.monotonic() + timeout
        while True:
            try:
                with urllib.request.urlopen(f'http://127.0.0.1:{port}/json/list',
                                            timeout=5) as reply:
                    pages = [t for t in json.load(reply) if t['type'] == 'page']
                if pages:
                    break
            except OSError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError('Chromium opened no page')
            time.sleep(0.2)
        self.ws = connect(pages[0]['webSocketDebuggerUrl'], max_size=None,
                          open_timeout=timeout)
        self._id = 0
        self.timeout = timeout
        self.call('Page.enable')

    def _devtools_port(self, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            line = self.proc.stderr.readline()
            if not line and self.proc.poll() is not None:
                break
            match = re.search(r'DevTools listening on ws://[^:]+:(\d+)/', line)
            if match:
                return int(match.group(1))
        raise RuntimeError('Chromium did not start its DevTools endpoint')

    def call(self, method, **params):
        """Send one DevTools command; return its result (events in between are dropped)."""
        self._id += 1
        ident = self._id
        self.ws.send(json.dumps({'id': ident, 'method': method, 'params': params}))
        deadline = time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            message = json.loads(self.ws.recv(timeout=max(0.1, deadline - time.monotonic())))
            if message.get('id') == ident:
                if 'error' in message:
                    raise RuntimeError(f'{method}: {message["error"]}')
                return message.get('result', {})
        raise TimeoutError(method)

    def open(self, url):
        """Navigate to ``url``."""
        self.call('Page.navigate', url=url)

    def evaluate(self, expression):
        """Return the value of a JavaScript expression in the page."""
        result = self.call('Runtime.evaluate', expression=expression, returnByValue=True)
        return result.get('result', {}).get('value')

    def screenshot(self):
        """Return a PNG of the page as bytes."""
        return base64.b64decode(self.call('Page.captureScreenshot', format='png')['data'])

    def close(self):
        """End Chromium and remove its user data directory."""
        try:
            self.ws.close()
        except Exception:  # noqa: B902 - already gone
            pass
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        shutil.rmtree(self.user_data, ignore_errors=True)
