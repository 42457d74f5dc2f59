"""``kafsim view``: review one session, or two side by side, in the Rerun viewer.

    kafsim view RUN.mcap                  # one session
    kafsim view BASELINE.mcap CANDIDATE.mcap   # two sessions in one viewer, signals overlaid

Writes one .rrd (RUN.rrd, or BASELINE_vs_CANDIDATE.rrd, beside the first recording; ``--out``
chooses another path) that holds the session(s) and the review layout, then opens it in the
viewer (``--rrd-only``: write it and stop). The layout (docs/recording.md, "Reviewing a session"):

- tabs of plots over the whole session: per joint reference and measured (deg) and the tracking
  error with its RMS against the paper's Figure 11 bound; velocity and joint torque; per motor
  duty, voltage, current and torque with the controller's estimate; encoder counts and ADC codes;
  controller phase and cycle and every status flag (state, trip cause, trip joint) in its own
  lane, with a close-up around a trip; trips and faults as vertical lines in every plot;
- a summary document (outcome, stop reason, trip, faults, RMS against the bounds, peaks, events),
  the 3D leg seen from its lateral side, and the event log;
- the session's identity (scenario, subject, start time, git revision, kafsim version, the
  scenario TOML) as recording properties (selection panel) and in the summary.

With two sessions, A (the first) and B share every plot, B in pink; the leg shows A.
Simulated time is the one timeline ``sim_time``. A truncated recording is refused: run
``kafsim recover`` first, or pass ``--recover`` (the review then ends with a "recording recovered"
event where the session was cut).

Without a display (no DISPLAY or WAYLAND_DISPLAY: a server, a container, ssh without X forwarding)
the native viewer cannot open a window: kafsim says so and offers ``--web`` (Rerun's web viewer,
served by the rerun-sdk on this machine's loopback interface only; kafsim prints its URL, e.g.
http://127.0.0.1:9090/?url=..., and serves until Ctrl-C; from another machine forward the two
ports, ``ssh -L 9090:127.0.0.1:9090 -L 9876:127.0.0.1:9876 HOST``) and ``--rrd-only``.
"""

from __future__ import annotations

import argparse
import math
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from kafsim.errors import InputError, KafsimError

__all__ = ["register", "rerun_executable", "review_path", "APPLICATION_ID", "TIMELINE"]

from kafsim.orchestrator.recording.review import APPLICATION_ID, TIMELINE  # noqa: E402


def register(sub):
    p = sub.add_parser("view", help="review one or two session recordings in the Rerun viewer",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recordings", nargs="+", metavar="RECORDING",
                   help="the session's .mcap file; a second one is overlaid on the first")
    p.add_argument("--rrd-only", action="store_true", help="write the .rrd, do not start the viewer")
    p.add_argument("--out", metavar="FILE.rrd", help="where to write the .rrd (default beside the first recording)")
    p.add_argument("--recover", action="store_true",
                   help="also read a truncated recording (every complete chunk)")
    p.add_argument("--web", action="store_true",
                   help="serve Rerun's web viewer on 127.0.0.1 and print its URL (no display needed); Ctrl-C ends it")
    p.add_argument("--web-port", type=int, default=None, metavar="PORT",
                   help="the web viewer's HTTP port with --web (default 9090 if free, else a free one); "
                        "the data port is a free one (9876 if free)")
    p.set_defaults(func=run)


#: the web viewer listens here only (never on other interfaces)
LOOPBACK = "127.0.0.1"


def has_display() -> bool:
    """Whether a native window can open: X11 or Wayland on Linux/BSD (macOS and Windows always can)."""
    if not sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def no_display_message(rrd: Path, recordings) -> str:
    args = " ".join(shlex.quote(str(r)) for r in recordings)
    from kafsim.terminal import kafsim_command
    k = kafsim_command()
    return (f"kafsim view: no display (DISPLAY and WAYLAND_DISPLAY are not set), so the Rerun viewer cannot open "
            f"its window (it would fail with winit's EventLoopError). The review is written: {rrd}.\n"
            f"  {k} view {args} --web       serve Rerun's web viewer on {LOOPBACK} and open the printed URL in a "
            f"browser (Ctrl-C ends it)\n"
            f"  {k} view {args} --rrd-only  only write the .rrd; open it on a machine with a display: rerun {rrd.name}")


def _free_port(preferred: int | None) -> int:
    """``preferred`` if it can be bound on the loopback, else a free port the system picks."""
    for port in ([preferred] if preferred else []) + [0]:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind((LOOPBACK, port))
            except OSError:
                continue
            return s.getsockname()[1]
    raise KafsimError("no free TCP port on the loopback interface")


def _stop_group(proc) -> None:
    """SIGTERM to the viewer's process group (wrapper and binary), SIGKILL after 10 s."""
    for sig, wait_s in ((signal.SIGTERM, 10), (signal.SIGKILL, 10)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout=wait_s)
            try:                                   # the group may outlive its leader for a moment
                os.killpg(proc.pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.2)
        except subprocess.TimeoutExpired:
            continue


def web_url(web_port: int, grpc_port: int) -> str:
    """The web viewer's address, with the data source (Rerun's gRPC proxy) in its query."""
    from urllib.parse import quote
    return f"http://{LOOPBACK}:{web_port}/?url={quote(f'rerun+http://{LOOPBACK}:{grpc_port}/proxy', safe='')}"


def serve_web(rrd: Path, web_port: int | None = None, ready_timeout_s: float = 60.0) -> int:
    """Serve ``rrd`` in Rerun's web viewer on the loopback until Ctrl-C (or SIGTERM); 0 when stopped so."""
    if web_port is not None and not 0 < web_port < 65536:
        raise InputError("--web-port", web_port, "a TCP port 1-65535")
    wport = _free_port(web_port or 9090)
    if web_port and wport != web_port:
        raise InputError("--web-port", web_port, "a free port on 127.0.0.1", "in use")
    gport = _free_port(9876 if wport != 9876 else None)
    cmd = [rerun_executable(), str(rrd), "--web-viewer", "--bind", LOOPBACK, "--web-viewer-port", str(wport),
           "--port", str(gport)]
    # its own process group: the rerun console script runs the viewer binary as a child, and both must end
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + ready_timeout_s
    while True:                                      # wait until the web server accepts connections
        if proc.poll() is not None:
            err = proc.stderr.read().strip().splitlines()
            raise KafsimError(f"the Rerun web viewer did not start (exit {proc.returncode})"
                              + (f": {err[-1]}" if err else ""))
        try:
            with socket.create_connection((LOOPBACK, wport), timeout=0.5):
                break
        except OSError:
            if time.monotonic() > deadline:
                _stop_group(proc)
                raise KafsimError(f"the Rerun web viewer did not listen on {LOOPBACK}:{wport} "
                                  f"within {ready_timeout_s:g} s") from None
            time.sleep(0.1)
    print(f"web viewer: {web_url(wport, gport)}\n(served on {LOOPBACK} only; open the URL in a browser on this "
          f"machine; Ctrl-C ends it)", flush=True)
    threading.Thread(target=proc.stderr.read, daemon=True).start()   # keep its log pipe drained

    def on_term(signum, frame):
        raise KeyboardInterrupt
    old = signal.signal(signal.SIGTERM, on_term)
    try:
        proc.wait()
    except KeyboardInterrupt:
        print("kafsim view: web viewer stopped", file=sys.stderr, flush=True)
        return 0
    finally:
        signal.signal(signal.SIGTERM, old)
        _stop_group(proc)
    raise KafsimError(f"the Rerun web viewer ended by itself (exit {proc.returncode})")


def rerun_executable() -> str:
    """Path of the ``rerun`` CLI: beside the running interpreter, else on PATH."""
    here = Path(sys.executable).parent / "rerun"
    if here.is_file() and os.access(here, os.X_OK):
        return str(here)
    found = shutil.which("rerun")
    if not found:
        raise KafsimError("the rerun CLI was not found (pip install rerun-sdk==0.41.0)")
    return found


def review_path(recordings: list[Path]) -> Path:
    """RUN.rrd beside RUN.mcap; A_vs_B.rrd beside A for two."""
    a = Path(recordings[0])
    if len(recordings) == 1:
        return a.with_suffix(".rrd")
    return a.with_name(f"{a.stem}_vs_{Path(recordings[1]).stem}.rrd")


def _line(label: str, path, s: dict) -> str:
    rms = s["rms_deg"] or {}
    r = ", ".join(f"{j} {v:.3f}" for j, v in rms.items() if v is not None and not math.isnan(v))
    trip = f"; trip at {s['trip']['t']:.3f} s: {s['trip']['cause']}" if s["trip"] else ""
    return (f"{label + ': ' if label else ''}{path}: {s['scenario']}, subject {s['subject']}, "
            f"{s['duration_s']:.3f} s simulated, {s['outcome']} ({s['stop_reason']}){trip}"
            + (f"; RMS error (deg) {r}" if r else ""))


def run(args) -> int:
    from kafsim.orchestrator.recording.review import write_review
    recs = [Path(r) for r in args.recordings]
    if args.web and args.rrd_only:
        raise InputError("--web", True, "not together with --rrd-only (which starts no viewer)")
    if args.web_port is not None and not args.web:
        raise InputError("--web-port", args.web_port, "given with --web")
    if len(recs) > 2:
        raise InputError("RECORDING", " ".join(map(str, recs)), "one recording, or two (A B) to overlay")
    out = Path(args.out) if args.out else review_path(recs)
    if out.suffix != ".rrd":
        raise InputError("--out", str(out), "a path ending in .rrd")
    if any(out.resolve() == r.resolve() for r in recs):
        raise InputError("--out", str(out), "a path other than the recordings")
    rrd, summaries = write_review(recs, out, recover=args.recover)
    labels = [""] if len(recs) == 1 else ["A", "B"]
    for lb, path, s in zip(labels, recs, summaries):
        print(_line(lb, path, s))
    print(f"wrote {rrd}" + (" (both sessions in one recording, overlaid; the layout is inside)" if len(recs) > 1
                            else " (the layout is inside)"))
    if args.rrd_only:
        return 0
    if args.web:
        return serve_web(rrd, args.web_port)
    if not has_display():
        print(no_display_message(rrd, recs), file=sys.stderr)
        return 1
    code = subprocess.call([rerun_executable(), str(rrd)])
    if code != 0:
        print(f"kafsim view: the Rerun viewer ended with exit status {code}.\n" + no_display_message(rrd, recs)
              .split("\n", 1)[1], file=sys.stderr)
    return code
