"""The project's console scripts (vista-train, vista-run, vista-eval, ...) as separate processes, started in
milliseconds instead of seconds.

A console script spends most of its start-up importing torch, transformers and Lightning (about 8 s each time
on 2 cores). Here one server process imports them once; each command is a process forked from it, which sets
its argv, environment, working folder and standard streams, then calls the script's own entry point (the
function pyproject.toml's [project.scripts] names). What a test sees is what a user's shell sees: a process of
its own with its pid, its exit code or death by signal, its stdout and stderr, and its own children.

`run` and `Popen` take subprocess's arguments. A command that is not one of the project's console scripts, or
that needs a preexec_fn (resource limits), runs through subprocess itself; tests/test_cli.py starts the
installed scripts through subprocess too, so the generated wrappers are run as well.

The server is started on first use, once per pytest process (per xdist worker), and stopped at exit. Nothing
is run in it but imports: a fork is safe because no thread (and no OpenMP pool) has started yet."""

from __future__ import annotations

import atexit
import json
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from importlib.metadata import distribution
from pathlib import Path

PIPE, DEVNULL, STDOUT, TimeoutExpired, CompletedProcess = (
    subprocess.PIPE,
    subprocess.DEVNULL,
    subprocess.STDOUT,
    subprocess.TimeoutExpired,
    subprocess.CompletedProcess,
)

BIN = Path(sys.executable).parent
SCRIPTS = {ep.name: ep.value for ep in distribution("vista-exp").entry_points if ep.group == "console_scripts"}

# the server: import the stack once, then fork a waiter per request, which forks the command and reports its
# wait status (the command's parent is the waiter, so the server never blocks and never reaps a stranger)
SERVER = r"""
import importlib, json, os, signal, socket, sys, traceback

path, modules = sys.argv[1], sys.argv[2].split(",")
for name in modules:
    importlib.import_module(name)
listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
listener.bind(path)
listener.listen(64)
threads = len(os.listdir("/proc/self/task"))
print("ready" if threads == 1 else f"{threads} threads after the imports: a fork would copy their locks", flush=True)
os.dup2(os.open(os.devnull, os.O_WRONLY), 1)


def command(request, fds):
    for target, fd in zip((0, 1, 2), fds):
        os.dup2(fd, target)
    for fd in fds:
        os.close(fd)
    os.chdir(request["cwd"])
    os.environ.clear()
    os.environ.update(request["env"])
    sys.argv = request["argv"]
    # what a fresh interpreter does with PYTHONPATH: its entries first on sys.path (a plug-in's package)
    extra = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p and p not in sys.path]
    sys.path[:0] = extra
    if os.environ.get("PYTHONFAULTHANDLER"):  # what a fresh interpreter does with it: stacks on SIGABRT/SIGSEGV
        import faulthandler

        faulthandler.enable(all_threads=True)
    # a fresh interpreter's dispositions (a suite started in the background ignores SIGINT)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    module, _, attr = request["entry"].partition(":")
    code = 0
    try:
        result = getattr(importlib.import_module(module), attr)()
        code = result if isinstance(result, int) else 0
    except SystemExit as stop:
        if stop.code is None or isinstance(stop.code, int):
            code = stop.code or 0
        else:
            print(stop.code, file=sys.stderr)
            code = 1
    except KeyboardInterrupt:
        traceback.print_exc()
        code = -signal.SIGINT
    except BaseException:
        traceback.print_exc()
        code = 1
    import atexit

    atexit._run_exitfuncs()  # what interpreter exit runs (coverage's data file among them)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:
            pass
    if code < 0:  # an uncaught Ctrl-C ends the process by SIGINT, as Python's own exit does
        signal.signal(-code, signal.SIG_DFL)
        os.kill(os.getpid(), -code)
    os._exit(code & 0xFF)


parent = os.getppid()
listener.settimeout(5.0)
while True:
    try:
        conn, _ = listener.accept()
    except TimeoutError:
        if os.getppid() != parent:  # the test process died without stopping us
            sys.exit(0)
        continue
    conn.settimeout(None)
    while True:  # reap finished waiters
        try:
            if os.waitpid(-1, os.WNOHANG)[0] == 0:
                break
        except ChildProcessError:
            break
    if os.fork() == 0:
        listener.close()
        message, fds, _, _ = socket.recv_fds(conn, 1 << 20, 3)
        if not message:  # a client that connected and left
            os._exit(0)
        pid = os.fork()
        if pid == 0:
            conn.close()
            command(json.loads(message), fds)
        for fd in fds:
            os.close(fd)
        try:
            conn.sendall(f"{pid}\n".encode())
            _, status = os.waitpid(pid, 0)
            conn.sendall(f"{status}\n".encode())
        except BrokenPipeError:  # the test stopped waiting for it
            pass
        os._exit(0)
    conn.close()
"""

# what a command imports before its first line; mujoco and the simulators are left to the command, as they
# read MUJOCO_GL when they are imported
PRELOAD = (
    "vista_exp.pipeline",
    "vista_exp.train",
    "vista_exp.evaluate",
    "vista_exp.demos",
    "vista_exp.models",
    "vista_exp.tracking.annotate",
    "vista_exp.data.importers.cli",
    "vista_exp.report.cli",
)


class _Server:
    def __init__(self):
        self.folder = tempfile.mkdtemp(prefix="vista-clis-")
        self.path = os.path.join(self.folder, "socket")
        # OpenBLAS single-threaded in the server (numpy's, scipy's and OpenCV's copies each start a pool at import):
        # the server then forks with no thread but its own, so no lock a pool thread holds is copied into a command
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
        self.proc = subprocess.Popen(
            [sys.executable, "-c", SERVER, self.path, ",".join(PRELOAD)], stdin=DEVNULL, stdout=PIPE, text=True, env=env
        )
        line = self.proc.stdout.readline()
        if line.strip() != "ready":
            self.proc.kill()
            raise RuntimeError(f"the preloaded command server did not start ({line.strip() or f'exit {self.proc.wait()}'})")
        atexit.register(self.stop)

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=30)
        for name in os.listdir(self.folder):
            os.unlink(os.path.join(self.folder, name))
        os.rmdir(self.folder)


_server: _Server | None = None
_server_lock = threading.Lock()


def _connect() -> socket.socket:
    global _server
    with _server_lock:
        if _server is None or _server.proc.poll() is not None:
            _server = _Server()
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.connect(_server.path)
    return sock


def _script(cmd) -> str | None:
    """The entry point of a project console script named by cmd[0], else None."""
    first = Path(str(cmd[0]))
    if first.name in SCRIPTS and (first.parent == BIN or str(cmd[0]) == first.name):
        return SCRIPTS[first.name]
    return None


class Popen:
    """subprocess.Popen's interface (pid, poll, wait, communicate, send_signal, kill, terminate, returncode,
    stdout/stderr pipes) for a project console script run in a forked, preloaded process."""

    def __init__(self, args, *, stdin=None, stdout=None, stderr=None, text=False, env=None, cwd=None):
        self.args = list(map(str, args))
        entry = _script(self.args)
        if entry is None:
            raise ValueError(f"{self.args[0]} is not one of the project's console scripts")
        if stdin not in (None, DEVNULL):
            raise ValueError("a preloaded command reads no standard input")
        self.stdout = self.stderr = None
        self.returncode = None
        ours, theirs = [], []
        devnull = os.open(os.devnull, os.O_RDWR)
        theirs.append(devnull)

        def stream(spec, default_fd):
            if spec is None:
                return default_fd
            if spec == DEVNULL:
                return devnull
            if spec == PIPE:
                r, w = os.pipe()
                ours.append(w)
                return r, w
            return spec.fileno() if hasattr(spec, "fileno") else spec

        out = stream(stdout, 1)
        if isinstance(out, tuple):
            self.stdout = os.fdopen(out[0], "r" if text else "rb")
            out = out[1]
        err = out if stderr == STDOUT else stream(stderr, 2)
        if isinstance(err, tuple):
            self.stderr = os.fdopen(err[0], "r" if text else "rb")
            err = err[1]
        request = {
            "argv": self.args,  # argv[0] the script's path, as a shell gives it (Lightning's DDP re-runs it)
            "entry": entry,
            "env": dict(os.environ if env is None else env),
            "cwd": str(cwd if cwd is not None else os.getcwd()),
        }
        self._sock = _connect()
        try:
            socket.send_fds(self._sock, [json.dumps(request).encode()], [devnull, out, err])
        finally:
            for fd in ours + theirs:
                os.close(fd)
        self._buffer = b""
        self.pid = int(self._line(None))
        self._readers: dict[str, threading.Thread] = {}
        self._read: dict[str, bytes | str] = {}

    def _line(self, timeout) -> bytes | None:
        """The server's next line (the pid, then the wait status), or None if none came within timeout."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while b"\n" not in self._buffer:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            if not select.select([self._sock], [], [], left)[0]:
                return None
            chunk = self._sock.recv(4096)
            if not chunk:
                raise RuntimeError(f"the preloaded command server lost {self.args[0]}")
            self._buffer += chunk
        line, self._buffer = self._buffer.split(b"\n", 1)
        return line

    def _status(self, timeout) -> int | None:
        line = self._line(timeout)
        return None if line is None else os.waitstatus_to_exitcode(int(line))

    def poll(self):
        if self.returncode is None:
            self.returncode = self._status(0.0)
        return self.returncode

    def wait(self, timeout=None):
        if self.returncode is None:
            self.returncode = self._status(timeout)
            if self.returncode is None:
                raise TimeoutExpired(self.args, timeout)
        return self.returncode

    def communicate(self, input=None, timeout=None):
        deadline = None if timeout is None else time.monotonic() + timeout
        for name in ("stdout", "stderr"):
            pipe = getattr(self, name)
            if pipe is not None and name not in self._readers:
                self._readers[name] = threading.Thread(target=lambda n=name, p=pipe: self._read.__setitem__(n, p.read()), daemon=True)
                self._readers[name].start()
        for thread in self._readers.values():
            thread.join(None if deadline is None else max(0.0, deadline - time.monotonic()))
            if thread.is_alive():
                raise TimeoutExpired(self.args, timeout)
        self.wait(None if deadline is None else max(0.0, deadline - time.monotonic()))
        return self._read.get("stdout"), self._read.get("stderr")

    def send_signal(self, sig):
        if self.poll() is None:
            os.kill(self.pid, sig)

    def terminate(self):
        self.send_signal(15)

    def kill(self):
        self.send_signal(9)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.wait()
        self.release()

    def release(self):
        """Close the pipes and the server connection; a pipe a reader thread still blocks on (a grandchild holds
        its other end) is left to that daemon thread: closing it would wait for the read."""
        for name in ("stdout", "stderr"):
            pipe, reader = getattr(self, name), self._readers.get(name)
            if pipe is not None and not (reader is not None and reader.is_alive()):
                pipe.close()
        self._sock.close()


class Hung(TimeoutExpired):
    """A command still running at its timeout: its message carries the end of its stderr, where the Python
    stacks it printed on SIGABRT (faulthandler; conftest sets PYTHONFAULTHANDLER) say where it was stuck."""

    def __str__(self):
        tail = self.stderr[-6000:] if isinstance(self.stderr, str) else (self.stderr or b"")[-6000:].decode(errors="replace")
        return f"{super().__str__()}; its stderr ends:\n{tail}"


def stderr_report(err: str, tail: int = 3000) -> str:
    """A failed command's stderr for an assertion message: the stacks one of its processes printed on a fatal
    signal (faulthandler's block; conftest sets PYTHONFAULTHANDLER for every process), which in a multi-process
    job come before the job's own traceback and would fall out of a tail, then the last `tail` characters."""
    fatal = err.find("Fatal Python error")
    return (err[fatal : fatal + 6000] + "\n...\n" if 0 <= fatal < len(err) - tail else "") + err[-tail:]


def communicate(proc, timeout: float):
    """proc.communicate(timeout=timeout) for a subprocess.Popen or a Popen here; a command still running then is
    sent SIGABRT (its stacks go to its stderr), killed if that did not end it, and raised as Hung."""
    try:
        return proc.communicate(timeout=timeout)
    except TimeoutExpired:
        if proc.poll() is None:
            proc.send_signal(signal.SIGABRT)
        try:
            out, err = proc.communicate(timeout=30)
        except TimeoutExpired:
            proc.kill()
            out, err = proc.communicate(timeout=30)
        raise Hung(proc.args, timeout, output=out, stderr=err) from None


def run(args, *, capture_output=False, timeout=None, check=False, preexec_fn=None, **kw) -> CompletedProcess:
    """subprocess.run for a command line; a project console script runs in a preloaded process. A command that
    outlives timeout raises Hung, with the stacks it was stuck in."""
    if capture_output:
        kw.update(stdout=PIPE, stderr=PIPE)
    if preexec_fn is not None or _script(args) is None:
        proc = subprocess.Popen(args, preexec_fn=preexec_fn, **kw)
    else:
        proc = Popen(args, **kw)
    # no `with proc:` block: Python 3.11 can give an exception raised through a with-block's exit a traceback
    # entry without a line number, on which pytest's report fails with INTERNALERROR and ends the whole run
    try:
        out, err = communicate(proc, timeout) if timeout is not None else proc.communicate()
    finally:
        if isinstance(proc, Popen):
            proc.release()
    done = CompletedProcess(proc.args, proc.returncode, out, err)
    if check:
        done.check_returncode()
    return done


def popen(args, **kw):
    """subprocess.Popen for a command line; a project console script runs in a preloaded process."""
    return Popen(args, **kw) if _script(args) is not None else subprocess.Popen(args, **kw)
