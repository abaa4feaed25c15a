"""A linear evaluator in Python over the `irle_evaluator` package (pip install ./evaluator/python).

Terminal 1:  irle-simulator --experiment demo
Terminal 2:  python evaluator/examples/python_evaluator.py --experiment demo --name py \
                 --weights=-0.1,-0.15,-0.75
Terminal 3:  irle-learner --experiment demo --robot crawler --evaluator py
"""

import argparse
import sys

import irle_evaluator

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--experiment", default="default")
parser.add_argument("--name", default="python")
parser.add_argument("--weights", required=True, help="comma-separated, e.g. -0.1,-0.15,-0.75")
args = parser.parse_args()
weights = [float(w) for w in args.weights.split(",")]


def judge(question: irle_evaluator.Question) -> int:
    """The linear evaluator: sign(<w, mu' - mu''>)."""
    margin = sum(w * (a - b) for w, a, b in zip(weights, question.first_mu, question.second_mu))
    return 0 if abs(margin) < 1e-10 else (1 if margin > 0 else -1)


irle_evaluator.serve(args.experiment, args.name, judge, len(weights),
                     lambda service: print(f"python evaluator: serving {service}", file=sys.stderr, flush=True))
print("python evaluator: stopped", file=sys.stderr, flush=True)
