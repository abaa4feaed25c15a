"""Serve an irle evaluator from Python.

An irle learner asks an evaluator which of two feature expectations, mu' and mu'', it prefers.
This package holds the protocol's message layouts (protocol version 5, docs/protocol.md) and
`serve`, which answers every question with a function of yours:

    import irle_evaluator

    def judge(question):               # a Question; return 1, -1 or 0
        return 1 if question.first_mu[0] < question.second_mu[0] else -1

    irle_evaluator.serve("demo", "py", judge)

`serve` blocks on irle's wake-up events (no polling), validates every request (version,
lengths, finiteness) and answers malformed ones with an error status, and returns cleanly on
SIGINT or SIGTERM. Ctrl-Z pauses it until `fg`, as any program.
"""

import ctypes
import dataclasses
import faulthandler
import math
import os
import signal
import sys
from typing import Callable, Dict, List, Optional

import iceoryx2 as iox2

PROTOCOL_VERSION = 5
MAX_FEATURES = 64
NAME_LEN = 64
MAX_SHOWN_STATES = 256
MESSAGE_LEN = 192
# Status codes of responses (irle_common::wire::status).
STATUS_OK = 0
STATUS_BAD_VERSION = 1
STATUS_BAD_LENGTH = 2
STATUS_NOT_FINITE = 3
STATUS_FAILED = 5
# irle's service limits (irle_common::services::Limits); every process of an experiment must
# open the services with the same ones.
MAX_CLIENTS = 64
MAX_NODES = 80
MAX_SERVERS = 1
MAX_IN_FLIGHT = 4
# Less free room than this in /dev/shm means it is full (as irle's processes judge it).
SHARED_MEMORY_FULL_BELOW = 1 << 20


class VerdictRequest(ctypes.Structure):
    """IrleVerdictRequest: which of mu' (first) and mu'' (second) is preferred?"""

    _fields_ = [
        ("version", ctypes.c_uint32),
        ("n_features", ctypes.c_uint32),
        ("query_id", ctypes.c_uint64),
        ("reply_to", ctypes.c_uint64),
        ("first_policy_id", ctypes.c_uint64),
        ("second_policy_id", ctypes.c_uint64),
        ("attempt", ctypes.c_uint32),
        ("n_states", ctypes.c_uint32),
        ("answered", ctypes.c_uint32),
        ("at_most", ctypes.c_uint32),
        ("learner", ctypes.c_uint8 * NAME_LEN),
        ("robot", ctypes.c_uint8 * NAME_LEN),
        ("first_mu", ctypes.c_double * MAX_FEATURES),
        ("second_mu", ctypes.c_double * MAX_FEATURES),
        ("first_actions", ctypes.c_uint16 * MAX_SHOWN_STATES),
        ("second_actions", ctypes.c_uint16 * MAX_SHOWN_STATES),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 payload type name irle's services are created with."""
        return "IrleVerdictRequest"


class VerdictResponse(ctypes.Structure):
    """IrleVerdictResponse: 1 (prefer first), 0 (indifferent) or -1, or an error status."""

    _fields_ = [
        ("version", ctypes.c_uint32),
        ("status", ctypes.c_int32),
        ("query_id", ctypes.c_uint64),
        ("verdict", ctypes.c_int32),
        ("n_features", ctypes.c_uint32),
        ("judge", ctypes.c_uint64),
        ("message", ctypes.c_uint8 * MESSAGE_LEN),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 payload type name irle's services are created with."""
        return "IrleVerdictResponse"


def layouts() -> Dict[str, dict]:
    """Size, alignment and field offsets of each message, to compare with irle's."""
    out = {}
    for struct in (VerdictRequest, VerdictResponse):
        out[struct.type_name()] = {
            "size": ctypes.sizeof(struct),
            "align": ctypes.alignment(struct),
            "offsets": {name: getattr(struct, name).offset for name, _ in struct._fields_},
        }
    return out


@dataclasses.dataclass
class Question:
    """One question, validated: which of `first_mu` (mu') and `second_mu` (mu'') is preferred?"""

    learner: str
    robot: str
    query_id: int
    first_mu: List[float]
    second_mu: List[float]
    attempt: int
    answered: int
    at_most: Optional[int]
    first_actions: List[int]
    second_actions: List[int]


class Refused(Exception):
    """A request that cannot be answered, with the status to send back."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


def _text(field) -> str:
    return bytes(field).split(b"\0", 1)[0].decode("utf-8", errors="replace")


def decode(request: VerdictRequest, n_features: Optional[int] = None) -> Question:
    """The request as a Question; raises Refused when it is malformed."""
    if request.version != PROTOCOL_VERSION:
        raise Refused(STATUS_BAD_VERSION, f"protocol version {request.version}, expected {PROTOCOL_VERSION}")
    k = request.n_features
    if not 1 <= k <= MAX_FEATURES or (n_features is not None and k != n_features):
        expected = n_features if n_features is not None else f"1..={MAX_FEATURES}"
        raise Refused(STATUS_BAD_LENGTH, f"the question has {k} features, this evaluator takes {expected}")
    first, second = list(request.first_mu[:k]), list(request.second_mu[:k])
    if not all(math.isfinite(v) for v in first + second):
        raise Refused(STATUS_NOT_FINITE, "a feature expectation is not finite")
    shown = request.n_states if request.n_states <= MAX_SHOWN_STATES else 0
    return Question(
        learner=_text(request.learner),
        robot=_text(request.robot),
        query_id=request.query_id,
        first_mu=first,
        second_mu=second,
        attempt=request.attempt,
        answered=request.answered,
        at_most=request.at_most or None,
        first_actions=list(request.first_actions[:shown]),
        second_actions=list(request.second_actions[:shown]),
    )


def response(query_id: int, n_features: int, verdict: int = 0, status: int = STATUS_OK, message: str = "", identity: int = 0) -> VerdictResponse:
    """A response to `query_id`: a verdict (from the judge of `identity`), or an error status
    with a message."""
    text = (ctypes.c_uint8 * MESSAGE_LEN)(*message.encode()[: MESSAGE_LEN - 1])
    return VerdictResponse(PROTOCOL_VERSION, status, query_id, verdict, n_features, identity, text)


def fingerprint(*parts) -> int:
    """A judge's identity from what makes it what it is (its weights, noise, seed...): a
    nonzero 64-bit number, the same in every run (docs/protocol.md, "Judge identity")."""
    import hashlib

    digest = hashlib.blake2b(repr(parts).encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") or 1


def answer(request: VerdictRequest, judge: Callable[[Question], int], n_features: Optional[int] = None, identity: int = 0) -> VerdictResponse:
    """The response to one request: the judge's verdict, or an error status."""
    k = n_features if n_features is not None else request.n_features
    try:
        question = decode(request, n_features)
    except Refused as refused:
        return response(request.query_id, k, status=refused.status, message=str(refused))
    try:
        given = judge(question)
        verdict = int(given)
    except Exception as error:  # the judge's failure goes back to the learner, named
        return response(request.query_id, k, status=STATUS_FAILED, message=f"the judge failed: {error}")
    # A score such as 0.3 is not a verdict: int() would make it 0, indifference.
    if verdict != given or verdict not in (1, 0, -1):
        return response(request.query_id, k, status=STATUS_FAILED, message=f"the judge answered {given!r}, not 1, 0 or -1")
    return response(request.query_id, k, verdict, identity=identity)


def check_name(what: str, text: str) -> str:
    """`text` if it is a name irle's learners can ask for (1 to 64 characters of
    [A-Za-z0-9_-], not starting with -), else a ValueError saying so."""
    allowed = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-")
    if not (1 <= len(text) <= NAME_LEN and set(text) <= allowed and not text.startswith("-")):
        raise ValueError(f"{what} {text!r} must be 1 to 64 characters of [A-Za-z0-9_-], not starting with -")
    return text


def service_name(experiment: str, name: str) -> str:
    """The name of evaluator `name`'s verdict service in `experiment`."""
    check_name("experiment name", experiment)
    check_name("evaluator name", name)
    return f"irle/{experiment}/evaluator/{name}/verdict"


def _event(node, name: str, max_nodes: int = MAX_NODES):
    return (
        node.service_builder(iox2.ServiceName.new(name))
        .event()
        .max_listeners(max_nodes)
        .max_notifiers(max_nodes)
        .max_nodes(max_nodes)
        .open_or_create()
    )


class SharedMemoryFull(RuntimeError):
    """/dev/shm, where iceoryx2 keeps its shared memory, has no room left."""


def shared_memory_problem(free: int, total: int) -> Optional[str]:
    """What to tell a user whose /dev/shm has `free` of `total` bytes, or None if it has room.
    Out of room, iceoryx2 dies of a bus error (SIGBUS) at the first page it cannot have, and all
    the user would see is "Bus error"."""
    if free >= SHARED_MEMORY_FULL_BELOW:
        return None
    return (
        f"shared memory is full: /dev/shm has {free // 1024} KiB free of {total // 1024} KiB, and "
        "iceoryx2 would die of a bus error (SIGBUS) at its first new page. Give it more room "
        "(Docker: run with --shm-size=1g; or mount -o remount,size=2g /dev/shm), or run fewer "
        "processes, or lower max_clients and max_nodes"
    )


def _check_shared_memory() -> None:
    """Raises SharedMemoryFull, in words, if /dev/shm is full (a room it cannot read passes)."""
    try:
        room = os.statvfs("/dev/shm")
    except OSError:
        return
    problem = shared_memory_problem(room.f_bavail * room.f_frsize, room.f_blocks * room.f_frsize)
    if problem is not None:
        raise SharedMemoryFull(problem)


def _raise_open_files_limit() -> None:
    """Raises this process's soft limit of open files to its hard limit, as irle's processes do:
    iceoryx2 holds a few files per client, more than many shells' soft limit of 1024 allows."""
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft < hard:
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
        except (ValueError, OSError):
            pass


def _node() -> "iox2.Node":
    """This process's iceoryx2 node; a PermissionError that says what to do when iceoryx2's
    directory belongs to another user of the machine (iceoryx2 says only InternalError)."""
    try:
        return iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    except Exception as error:
        root = iox2.config.global_config().global_cfg.root_path.to_string()
        uid = os.geteuid()
        try:
            owner = os.stat(root).st_uid
        except OSError:
            raise error
        if owner == uid or uid == 0:
            raise
        raise PermissionError(
            f"iceoryx2's directory {root} belongs to another user (uid {owner}), and iceoryx2 lets one user a machine use it; "
            f'give yourself your own: put `[global]`, `root-path = "/tmp/iceoryx2-{uid}/"` and `prefix = "iox2_{uid}_"` '
            "on three lines in ~/.config/iceoryx2/iceoryx2.toml (iceoryx2 reads that file in every language, so irle's "
            "learners find the same services)"
        ) from error


def serve(experiment: str, name: str, judge: Callable[[Question], int], n_features: Optional[int] = None, ready: Optional[Callable[[str], None]] = None, person: bool = False, identity: int = 0, max_clients: int = MAX_CLIENTS, max_nodes: int = MAX_NODES, declare_working: bool = False) -> None:
    """Answers every question put to evaluator `name` of `experiment` with `judge` until SIGINT
    or SIGTERM; `n_features`, if given, refuses questions of another length; `ready` is called
    with the service name once it is served. With `person`, the service declares that a person
    answers (the event service `<service>/person`), so learners wait for each answer as long as
    this process runs instead of giving up after their --wait-timeout. `identity` (see
    `fingerprint`) tells learners who answers, so a learner never mixes two judges' answers
    under one name; 0 declares nothing. `max_clients` and `max_nodes` must be the learners'
    --max-clients and --max-nodes. With `declare_working`, the service declares that it is
    working (the event service `<service>/working`) while `judge` runs, so learners wait past
    their --wait-timeout for a judge that waits on work outside this process and its children
    (a model on a GPU server, a web service, a process it did not start); a judge that
    computes here needs nothing declared, since its CPU time is seen. A full /dev/shm raises
    SharedMemoryFull before anything is opened."""
    _check_shared_memory()
    _raise_open_files_limit()
    node = _node()
    service_id = service_name(experiment, name)
    service = (
        node.service_builder(iox2.ServiceName.new(service_id))
        .request_response(VerdictRequest, VerdictResponse)
        .max_clients(max_clients)
        .max_servers(MAX_SERVERS)
        .max_nodes(max_nodes)
        .max_active_requests_per_client(MAX_IN_FLIGHT)
        .max_response_buffer_size(MAX_IN_FLIGHT)
        .open_or_create()
    )
    server = service.server_builder().create()
    # Held while serving: its existence is the declaration.
    declared = _event(node, service_id + "/person", max_nodes) if person else None
    requests = _event(node, service_id + "/requests", max_nodes).listener_builder().create()
    # Each client names its own wake-up event in `reply_to`; 0 means the shared one.
    wake_ups = {0: _event(node, service_id + "/responses", max_nodes).notifier_builder().create()}

    def wake(token: int) -> None:
        if token not in wake_ups:
            event = _event(node, f"{service_id}/responses/{token:016x}", max_nodes)
            wake_ups[token] = event.notifier_builder().create()
        wake_ups[token].notify()

    waitset = iox2.WaitSetBuilder.new().create(iox2.ServiceType.Ipc)
    guard = waitset.attach_notification(requests)
    # iceoryx2 puts its signal handlers in place at its first wait; ours go in after them.
    waitset.wait_and_process_with_timeout(iox2.Duration.from_millis(1))
    stopping = _own_signals()
    if ready is not None:
        ready(service_id)
    try:
        while True:
            tokens, working = set(), None
            while True:
                active = server.receive()
                if active is None:
                    break
                if declare_working and working is None:
                    # Held while this wake's questions are judged: its existence is the word.
                    working = _event(node, service_id + "/working", max_nodes)
                request = active.payload().contents
                active.send_copy(answer(request, judge, n_features, identity))
                tokens.add(request.reply_to)
                active.delete()
            del working
            for token in sorted(tokens):
                wake(token)
            (_, result) = waitset.wait_and_process_with_timeout(iox2.Duration.from_secs(1))
            if result == iox2.WaitSetRunResult.TerminationRequest or stopping.stopped(result):
                return
            requests.try_wait()
    except KeyboardInterrupt:
        return
    finally:
        del guard
        del declared
        stopping.restore()


class _Signals:
    """SIGINT and SIGTERM noted here, so that another signal that cuts a wait short (SIGCONT
    after Ctrl-Z and `fg`) is not taken for a stop; the handlers replaced, to restore."""

    def __init__(self, previous: Dict[int, object]):
        self.previous = previous
        self.received: List[int] = []

    def stopped(self, result: object) -> bool:
        """Whether to stop after a wait that ended with `result`."""
        if not self.previous:
            # Not the main thread: iceoryx2's handling, where any interrupt stops.
            return result == iox2.WaitSetRunResult.Interrupt
        return bool(self.received)

    def restore(self) -> None:
        for number, handler in self.previous.items():
            signal.signal(number, handler)


def _own_signals() -> _Signals:
    """Notes SIGINT, SIGTERM and SIGHUP (a closing terminal; left ignored under nohup) itself,
    and gives Ctrl-Z (SIGTSTP) and background terminal reads and writes (SIGTTIN, SIGTTOU)
    their default action back: iceoryx2 catches them, so Ctrl-Z ended the evaluator instead of
    pausing it. Only the main thread can."""
    previous: Dict[int, object] = {}
    noted = _Signals(previous)
    try:
        for number in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            if number == signal.SIGHUP and signal.getsignal(number) == signal.SIG_IGN:
                continue
            previous[number] = signal.signal(number, lambda n, _frame: noted.received.append(n))
        for number in (signal.SIGTSTP, signal.SIGTTIN, signal.SIGTTOU):
            previous[number] = signal.signal(number, signal.SIG_DFL)
    except ValueError:
        noted.restore()
        previous.clear()
    return noted


def _weights(text: str) -> List[float]:
    """`--weights`: comma-separated finite numbers, at most MAX_FEATURES of them."""
    import argparse

    try:
        weights = [float(w) for w in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not comma-separated numbers (e.g. -0.1,-0.15,-0.75)")
    if not all(math.isfinite(w) for w in weights):
        raise argparse.ArgumentTypeError(f"{text!r} has a non-finite weight")
    if len(weights) > MAX_FEATURES:
        raise argparse.ArgumentTypeError(f"{len(weights)} weights, more than the {MAX_FEATURES} features a message holds")
    return weights


def _count(most: int):
    """An argparse type: a whole number from 1 to `most` (irle's service limits)."""
    import argparse

    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number")
        if not 1 <= n <= most:
            raise argparse.ArgumentTypeError(f"{n} is not in 1..={most}")
        return n

    return parse


def main() -> int:
    """`python -m irle_evaluator --experiment E --name N --weights w1,w2,...`: a linear evaluator."""
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m irle_evaluator",
        description="A linear irle evaluator in Python: prefers the behaviour of the higher <w, mu>.",
    )
    parser.add_argument("--experiment", default="default", help="the learners' --experiment (default: default)")
    parser.add_argument("--name", default="python", help="the evaluator's name, the learners' --evaluator (default: python)")
    parser.add_argument("--weights", required=True, type=_weights, help="comma-separated, e.g. -0.1,-0.15,-0.75")
    parser.add_argument("--indifference", type=float, default=1e-10, help="|<w, mu' - mu''>| below this is indifference (default 1e-10)")
    parser.add_argument("--max-clients", type=_count(4096), default=MAX_CLIENTS, help="the learners' --max-clients (default 64)")
    parser.add_argument("--max-nodes", type=_count(8192), default=MAX_NODES, help="the learners' --max-nodes (default 80)")
    args = parser.parse_args()
    if not (math.isfinite(args.indifference) and args.indifference >= 0):
        parser.error(f"--indifference {args.indifference} must be finite and non-negative")
    try:
        service_name(args.experiment, args.name)
    except ValueError as error:
        parser.error(str(error))
    weights = args.weights

    def linear(question: Question) -> int:
        margin = sum(w * (a - b) for w, a, b in zip(weights, question.first_mu, question.second_mu))
        return 0 if abs(margin) < args.indifference else (1 if margin > 0 else -1)

    iox2.set_log_level(iox2.LogLevel.Error)
    # Should shared memory run out mid-run, the bus error at least names where it struck.
    faulthandler.enable()
    ready = lambda s: print(f"python evaluator: serving {s}", file=sys.stderr, flush=True)
    identity = fingerprint("linear", weights, args.indifference)
    try:
        serve(args.experiment, args.name, linear, len(weights), ready, identity=identity, max_clients=args.max_clients, max_nodes=args.max_nodes)
    except (PermissionError, SharedMemoryFull) as error:
        print(f"python evaluator: {error}", file=sys.stderr, flush=True)
        return 1
    print("python evaluator: stopped", file=sys.stderr, flush=True)
    return 0
