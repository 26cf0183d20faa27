"""Real releases for the tests, built in seconds: the zoo entry on the tiny world is resolved by the
CLI as ``fit`` would resolve it, its freshly initialised weights are saved as a Lightning-style
checkpoint beside the resolved config (a run folder's layout), and ``export_release`` turns that
into a release. A local HTTP server serves release directories, with Range requests, and can cut
a connection or flip a byte on demand."""

from __future__ import annotations

import http.server
import pathlib
import threading

import torch
import yaml

from mapworld.hub import export_release
from mapworld.lightning_cli import lightning_cli

ROOT = pathlib.Path(__file__).parents[1]
TINY = str(ROOT / "configs" / "data" / "world_tiny.yaml")


def fake_run(entry: str, run: pathlib.Path, *overrides: str) -> pathlib.Path:
    """``run/config.yaml`` + ``run/checkpoints/init.ckpt`` of zoo entry ``entry`` on the tiny world
    (the weights as initialised with seed 0); returns the checkpoint."""
    torch.manual_seed(0)
    cli = lightning_cli(["--config", str(ROOT / "zoo" / f"{entry}.yaml"), "--config", TINY, *overrides], run=False)
    (run / "checkpoints").mkdir(parents=True, exist_ok=True)
    config = yaml.safe_load(cli.parser.dump(cli.config, skip_none=False))
    (run / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    ckpt = run / "checkpoints" / "init.ckpt"
    torch.save({"state_dict": cli.model.state_dict(), "epoch": 0, "global_step": 0}, ckpt)
    return ckpt


def make_release(entry: str, to: pathlib.Path, work: pathlib.Path, *overrides: str, **kwargs):
    return export_release(fake_run(entry, work / entry, *overrides), to, **kwargs)


class ReleaseServer:
    """``http://127.0.0.1:<port>/`` serving ``root`` (GET with byte ranges). ``cut_after[path] = n``
    makes the next response for ``path`` stop after n body bytes (the connection is closed);
    ``flip[path] = i`` serves byte i of the file altered. ``requests`` logs (path, Range header)."""

    def __init__(self, root: pathlib.Path, prefix: str = ""):
        self.root, self.prefix = pathlib.Path(root), prefix
        self.cut_after: dict[str, int] = {}
        self.flip: dict[str, int] = {}
        self.requests: list[tuple[str, str | None]] = []
        server = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_GET(self):
                server.requests.append((self.path, self.headers.get("Range")))
                relative = self.path[len(server.prefix):] if self.path.startswith(server.prefix) else None
                file = server.root / (relative or "").lstrip("/")
                if relative is None or not file.is_file():
                    self.send_error(404)
                    return
                data = bytearray(file.read_bytes())
                if self.path in server.flip:
                    data[server.flip[self.path]] ^= 0xFF
                start = 0
                if self.headers.get("Range"):
                    start = int(self.headers["Range"].split("=")[1].split("-")[0])
                    if start >= len(data):
                        self.send_error(416)
                        return
                    self.send_response(206)
                    self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
                else:
                    self.send_response(200)
                self.send_header("Content-Length", str(len(data) - start))
                self.end_headers()
                body = bytes(data[start:])
                cut = server.cut_after.pop(self.path, None)
                if cut is not None:
                    self.wfile.write(body[:cut])
                    self.wfile.flush()
                    self.close_connection = True
                    self.connection.shutdown(2)
                    return
                self.wfile.write(body)

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}{prefix}"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.httpd.shutdown()
        self.httpd.server_close()
