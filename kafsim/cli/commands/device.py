"""``kafsim device``: the controller board on a serial port (real or emulated).

    kafsim device ports                 list the serial ports pyserial finds, with USB ids; an Arduino
                                        Due is marked (native port 2341:003e, programming port
                                        2341:003d, both /dev/ttyACM*)
    kafsim device hello PORT            the board's HELLO: firmware, version, layout hash, tick
    kafsim device emulate [--target host|qemu]
                                        run the emulated board on a pty until Ctrl-C, SIGTERM or
                                        SIGHUP: the firmware built for this PC (host, default) or
                                        for the Due's Cortex-M3 in QEMU (qemu: processor in the loop)
    kafsim device build --target due [--core PATH] [--out DIR]
                                        compile and link the Due firmware against the Arduino SAM
                                        core (--core or $KAFSIM_SAM_CORE): ELF, .bin for bossac, map,
                                        sizes (docs/hil.md, "Build and flash the Due")

The protocol is ``docs/protocol.md``; running against a real board, ``docs/hil.md``.
"""

from __future__ import annotations

import argparse
import signal
import sys

__all__ = ["register", "DUE_USB_IDS", "DUE_HINT"]

#: Arduino Due USB ids (vendor 0x2341): native port and programming port (16U2)
DUE_USB_IDS = {(0x2341, 0x003E): "Arduino Due native USB port (use this one)",
               (0x2341, 0x003D): "Arduino Due programming port (not for the bridge: 4 ms "
                                 "flushes, resets on open)"}


#: baud rates the emulator can set on its pty (cosmetic: a pty has no baud rate)
_EMULATOR_BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 921600, 1000000, 2000000)


def register(sub):
    p = sub.add_parser("device", help="the controller board on a serial port: ports, hello, emulate, build",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    dsub = p.add_subparsers(dest="device_command", metavar="SUBCOMMAND")

    q = dsub.add_parser("ports", help="list serial ports")
    q.set_defaults(func=run_ports)

    h = dsub.add_parser("hello", help="print the board's HELLO (name, version, layout hash, tick)")
    h.add_argument("port", metavar="PORT", help="serial device, pty path or pyserial URL")
    h.add_argument("--baud", type=int, default=921600, help="baud rate (default 921600; "
                   "ignored by the Due's native USB port)")
    h.add_argument("--timeout", type=float, default=0.2, help="seconds to wait per attempt (default 0.2)")
    h.set_defaults(func=run_hello)

    e = dsub.add_parser("emulate", help="run the emulated board on a pty (prints its path; Ctrl-C, SIGTERM or "
                                        "SIGHUP stops it)")
    e.add_argument("--target", choices=("host", "qemu"), default="host",
                   help="host: the firmware compiled for this PC (default); qemu: compiled for the Due's "
                        "Cortex-M3 and run in QEMU (docs/hil.md, processor in the loop)")
    e.add_argument("--baud", type=int, default=921600, help="baud rate set on the pty (default 921600)")
    e.add_argument("--watchdog-ms", type=int, default=None,
                   help="default watchdog of the emulated board (ms; default 100; host target only)")
    e.set_defaults(func=run_emulate)

    b = dsub.add_parser("build", help="compile and link the board firmware for the Arduino Due (ELF, .bin, map, "
                                      "sizes)")
    b.add_argument("--target", choices=("due",), default="due", help="the board (only due)")
    b.add_argument("--core", metavar="PATH", default=None,
                   help="folder of the Arduino SAM core (default: $KAFSIM_SAM_CORE)")
    b.add_argument("--out", metavar="DIR", default="build/due", help="output folder (default build/due)")
    b.set_defaults(func=run_build)
    p.set_defaults(func=lambda args: _no_subcommand(p))


def _no_subcommand(parser) -> int:
    parser.print_help()
    return 2


#: how an Arduino Due appears, printed by ``kafsim device ports`` (docs/hil.md)
DUE_HINT = ("an Arduino Due appears as /dev/ttyACM<N> with USB id 2341:003e (its native USB port: the one "
            "the bridge uses) or 2341:003d (its programming port); see docs/hil.md")


def run_ports(args) -> int:
    from serial.tools import list_ports

    ports = sorted(list_ports.comports(), key=lambda p: p.device)
    print("serial ports of this machine (pyserial's list: built-in UARTs /dev/ttyS*, USB serial "
          "/dev/ttyUSB* and /dev/ttyACM*), with their USB id VID:PID where they have one:")
    if not ports:
        print("  none found")
    due = False
    for p in ports:
        note = DUE_USB_IDS.get((p.vid, p.pid), "")
        due = due or bool(note)
        desc = p.description if p.description and p.description not in ("n/a", p.device, p.name) else ""
        usb = f"USB {p.vid:04x}:{p.pid:04x}" if p.vid is not None and p.pid is not None else \
            "no USB id (a built-in or virtual UART, not a board)"
        print("  " + "  ".join(x for x in (p.device, desc, usb, f"<- {note}" if note else "") if x))
    if not due:
        print(f"no Arduino Due among them: {DUE_HINT}")
    print("without a board: kafsim device emulate (the emulated board on a pty)")
    return 0


def run_hello(args) -> int:
    from kafsim.hw_bridge import protocol as P
    from kafsim.hw_bridge.serial_slave import query_hello
    from kafsim.errors import InputError, check_range

    timeout = check_range("--timeout", args.timeout, 0.0, 60.0, lo_open=True, unit="s")
    if args.baud <= 0:
        raise InputError("--baud", args.baud, "a positive whole number")
    h = query_hello(args.port, args.baud, timeout_s=timeout)
    ours = P.layout_hash()
    same = h.layout_hash == ours
    s = h.stats
    print(f"board:        {h.name} {'.'.join(map(str, h.firmware_version))} (protocol {h.version})")
    print(f"layout hash:  {h.layout_hash:#010x} "
          + ("(matches this kafsim)" if same else
             f"(DIFFERS from this kafsim's {ours:#010x}: rebuild and flash the firmware, docs/hil.md)"))
    print(f"parameters:   {h.n_params}")
    print(f"state:        {P.State.NAMES.get(h.state, h.state)}")
    print(f"tick:         {'none' if h.tick is None else h.tick}")
    print(f"watchdog:     {h.watchdog_ms} ms")
    print(f"counters:     {s.steps} steps, {s.repeats} repeated ticks, {s.bad_frames} bad frames, "
          f"{s.watchdog_trips} watchdog trips, {s.late_ticks} late ticks")
    print(f"pwm applied:  {' '.join(map(str, h.pwm_applied))}")
    return 0 if same else 1


def run_build(args) -> int:
    from kafsim.hw_bridge import due_build as D

    core = D.find_core(args.core)          # SamCoreMissing (exit 2) says what to get
    why = D.missing_tools()
    if why:
        print(f"kafsim device build: {why}", file=sys.stderr)
        return 1
    b = D.build_due(core, args.out)
    print(f"Due firmware ({D.BOARD}, {b.toolchain}; SAM core {b.core}):")
    for what, path in (("ELF", b.elf), ("bin", b.bin), ("map", b.map)):
        print(f"  {what:4s} {path}")
    print(D.size_table(b))
    print(f"flash it: stty -F /dev/ttyACM0 1200; bossac --port=ttyACM0 --usb-port=false -e -w -v -b {b.bin} -R   "
          f"(the programming port; docs/hil.md)")
    return 0


def run_emulate(args) -> int:
    from kafsim.errors import InputError

    if args.watchdog_ms is not None and not 1 <= args.watchdog_ms <= 65535:
        raise InputError("--watchdog-ms", args.watchdog_ms, "1 to 65535 ms")
    if args.baud not in _EMULATOR_BAUDS:
        raise InputError("--baud", args.baud, f"one of {', '.join(map(str, _EMULATOR_BAUDS))}")
    if args.target == "qemu":
        from kafsim.hw_bridge.pil import missing_tools, start_qemu_board
        if args.watchdog_ms is not None:
            raise InputError("--watchdog-ms", args.watchdog_ms, "not given with --target qemu (the firmware's "
                             "default is 100 ms; START sets a session's watchdog)")
        why = missing_tools()
        if why:
            print(f"kafsim device emulate: {why}", file=sys.stderr)
            return 1
        emu = start_qemu_board(echo_stderr=True)
        what = f"Cortex-M3 board in QEMU ({emu.boot_line})"
    else:
        from kafsim.hw_bridge.emulator import start_emulator
        emu = start_emulator(baud=args.baud, watchdog_ms=args.watchdog_ms, echo_stderr=True)
        what = "emulated board"
    print(emu.port, flush=True)
    print(f"{what} on {emu.port}; Ctrl-C, SIGTERM or SIGHUP stops it", file=sys.stderr, flush=True)

    stopped = []

    def on_signal(signum, frame):
        stopped.append(signal.Signals(signum).name)
        raise KeyboardInterrupt

    # SIGTERM and SIGHUP stop it as cleanly as Ctrl-C: a shell that starts it in the background
    # (cmd &) makes it ignore SIGINT, and a closed terminal or `kill` sends these
    old = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        emu.process.wait()
    except KeyboardInterrupt:
        pass
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        emu.stop()
    if stopped:
        print(f"kafsim device emulate: stopped on {stopped[0]}", file=sys.stderr, flush=True)
    return 0
