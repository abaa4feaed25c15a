"""A linear evaluator in Python, serving irle's `verdict` service over iceoryx2.

It shows everything an external evaluator needs (see docs/protocol.md): the two message
layouts as ctypes structures with irle's type names, the service and its two companion event
services with irle's limits, and the answer loop.

Terminal 1:  irle-simulator --experiment demo
Terminal 2:  python evaluator/examples/python_evaluator.py --experiment demo --name py \
                 --weights=-0.1,-0.15,-0.75
Terminal 3:  irle-learner --experiment demo --robot crawler --evaluator py

Needs `pip install iceoryx2==0.10.0`.
"""

import argparse
import ctypes
import sys

import iceoryx2 as iox2

PROTOCOL_VERSION = 4
MAX_FEATURES = 64
NAME_LEN = 64
MAX_SHOWN_STATES = 256
MESSAGE_LEN = 192
STATUS_OK, STATUS_BAD_VERSION, STATUS_BAD_LENGTH, STATUS_NOT_FINITE = 0, 1, 2, 3
# irle's service limits (irle_common::services::Limits); every process must use the same.
MAX_CLIENTS, MAX_NODES = 64, 80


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
        return "IrleVerdictRequest"


class VerdictResponse(ctypes.Structure):
    """IrleVerdictResponse: 1 (prefer first), 0 (indifferent) or -1, or an error status."""

    _fields_ = [
        ("version", ctypes.c_uint32),
        ("status", ctypes.c_int32),
        ("query_id", ctypes.c_uint64),
        ("verdict", ctypes.c_int32),
        ("n_features", ctypes.c_uint32),
        ("message", ctypes.c_uint8 * MESSAGE_LEN),
    ]

    @staticmethod
    def type_name() -> str:
        return "IrleVerdictResponse"


def answer(request: VerdictRequest, weights: list, indifference: float) -> VerdictResponse:
    """Validates one request and decides it with the linear evaluator sign(<w, mu' - mu''>)."""
    k = len(weights)

    def error(status: int, text: str) -> VerdictResponse:
        message = (ctypes.c_uint8 * MESSAGE_LEN)(*text.encode()[:MESSAGE_LEN])
        return VerdictResponse(PROTOCOL_VERSION, status, request.query_id, 0, k, message)

    if request.version != PROTOCOL_VERSION:
        return error(STATUS_BAD_VERSION, f"protocol version {request.version}, expected {PROTOCOL_VERSION}")
    if request.n_features != k:
        return error(STATUS_BAD_LENGTH, f"this evaluator has {k} features, the question has {request.n_features}")
    margin = 0.0
    for i in range(k):
        first, second = request.first_mu[i], request.second_mu[i]
        if first != first or second != second or abs(first) == float("inf") or abs(second) == float("inf"):
            return error(STATUS_NOT_FINITE, f"feature {i} is not finite")
        margin += weights[i] * (first - second)
    verdict = 0 if abs(margin) < indifference else (1 if margin > 0 else -1)
    return VerdictResponse(PROTOCOL_VERSION, STATUS_OK, request.query_id, verdict, k)


def event_service(node, name: str):
    return (
        node.service_builder(iox2.ServiceName.new(name))
        .event()
        .max_listeners(MAX_NODES)
        .max_notifiers(MAX_NODES)
        .max_nodes(MAX_NODES)
        .open_or_create()
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiment", default="default")
    parser.add_argument("--name", default="python")
    parser.add_argument("--weights", required=True, help="comma-separated, e.g. -0.1,-0.15,-0.75")
    parser.add_argument("--indifference", type=float, default=1e-10)
    args = parser.parse_args()
    weights = [float(w) for w in args.weights.split(",")]

    iox2.set_log_level(iox2.LogLevel.Error)
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    name = f"irle/{args.experiment}/evaluator/{args.name}/verdict"
    service = (
        node.service_builder(iox2.ServiceName.new(name))
        .request_response(VerdictRequest, VerdictResponse)
        .max_clients(MAX_CLIENTS)
        .max_servers(4)
        .max_nodes(MAX_NODES)
        .max_active_requests_per_client(16)
        .max_response_buffer_size(16)
        .open_or_create()
    )
    server = service.server_builder().create()
    requests = event_service(node, name + "/requests").listener_builder().create()
    # Each client names its own wake-up event in `reply_to`; 0 means the shared one.
    wake_ups = {0: event_service(node, name + "/responses").notifier_builder().create()}

    def wake(token: int):
        if token not in wake_ups:
            event = event_service(node, f"{name}/responses/{token:016x}")
            wake_ups[token] = event.notifier_builder().create()
        wake_ups[token].notify()

    waitset = iox2.WaitSetBuilder.new().create(iox2.ServiceType.Ipc)
    guard = waitset.attach_notification(requests)
    print(f"python evaluator: serving {name}", file=sys.stderr, flush=True)

    while True:
        tokens = set()
        while True:
            active = server.receive()
            if active is None:
                break
            request = active.payload().contents
            active.send_copy(answer(request, weights, args.indifference))
            tokens.add(request.reply_to)
            active.delete()
        for token in sorted(tokens):
            wake(token)
        (_, result) = waitset.wait_and_process_with_timeout(iox2.Duration.from_secs(1))
        if result in (iox2.WaitSetRunResult.TerminationRequest, iox2.WaitSetRunResult.Interrupt):
            break
        requests.try_wait()
    del guard
    print("python evaluator: stopped", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
