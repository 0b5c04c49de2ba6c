"""The course assignments (notebooks/assignments), through Otter as an instructor uses them:
the instructor notebooks pass all their checks, the committed student notebooks are what
`scripts/make_assignments.py` makes of them, and a student notebook with its gaps unfilled
scores 0 with a readable message for every check instead of crashing the grader. For the
questions of `WRONG`, plausible wrong answers are each caught by a check: a visible one, or
for those that pass the visible checks, a hidden one."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "scripts"))
import make_assignments  # noqa: E402

NAMES = make_assignments.assignment_names()
ENV = make_assignments.otter_env()


def test_seven_assignments_each_handed_out():
    assert len(NAMES) >= 7, NAMES
    student = sorted(p.name for p in (make_assignments.ASSIGNMENTS / "student").iterdir() if p.is_dir())
    assert student == NAMES, "every instructor notebook has a committed student notebook, and no other is there"
    for name in NAMES:
        config = nbformat.read(make_assignments.SOURCE / name / f"{name}.ipynb", as_version=4).cells[0].source
        assert config.startswith("# ASSIGNMENT CONFIG") and f"name: {name}\n" in config, name


def test_the_timings_are_written_for_every_assignment():
    """The instructor guide's timings come from `make_assignments.py --record`, one row an assignment."""
    text = make_assignments.TIMINGS.read_text()
    assert text.startswith("# Assignment timings\n\nWritten by `python scripts/make_assignments.py --record` (")
    rows = re.findall(r"^\| `(\w+)` \| (\d+) \| (\d+) \|$", text, flags=re.M)
    assert [name for name, *_ in rows] == NAMES, "run python scripts/make_assignments.py --record"
    assert "timings.md" in (make_assignments.ASSIGNMENTS / "README.md").read_text()
    fields = {"command": "python scripts/make_assignments.py --record", "date": "2026-01-01 00:00 UTC",
              "commit": "abc1234", "CPU": "a CPU, 2 cores, torch AVX2", "load": "0.10 at the start, 1.00 at the end"}
    written = make_assignments.format_timings([("00_task_reward", 31.4, 20.6)], fields)
    assert "commit abc1234) on a CPU, 2 cores, torch AVX2;\nload average 0.10 at the start" in written
    assert written.endswith("| `00_task_reward` | 31 | 21 |\n")


def test_nbmake_leaves_the_assignments_alone():
    collected = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "notebooks"],
        cwd=ROOT, env=ENV, capture_output=True, text=True,
    ).stdout
    assert "02_birdview.ipynb" in collected, collected
    assert "assignments" not in collected, collected


@pytest.fixture(scope="module", params=NAMES)
def made(request, tmp_path_factory):
    """One assignment made into a temporary folder; `otter assign` runs every check on the solutions."""
    name = request.param
    out = tmp_path_factory.mktemp(name)
    make_assignments.make(name, out)  # raises RuntimeError with Otter's report if a check fails
    return name, out


@pytest.mark.slow
def test_instructor_notebook_passes_its_checks(made):
    name, out = made
    assert (out / "autograder" / name / f"{name}-autograder.zip").is_file()
    solutions = nbformat.read(out / "autograder" / name / f"{name}.ipynb", as_version=4)
    assert solutions.metadata["otter"]["tests"], "the autograder notebook carries the checks"


@pytest.mark.slow
def test_student_notebook_is_up_to_date(made):
    name, out = made
    stale = make_assignments.out_of_date([name], out)
    assert not stale, f"regenerating changed {stale}: run python scripts/make_assignments.py {name}"


@pytest.mark.slow
def test_unfilled_student_notebook_fails_readably(made, tmp_path):
    name, out = made
    graded = make_assignments.grade(name, out, tmp_path)
    assert graded.returncode == 0 and "Traceback" not in graded.stdout + graded.stderr, graded.stdout + graded.stderr
    results = json.loads((tmp_path / "results.json").read_text())
    questions = [t for t in results["tests"] if t["name"] != "Public Tests"]
    assert questions and all(t["score"] == 0 and t["max_score"] > 0 for t in questions), questions
    for question in questions:
        failures = question["output"].count("Test case failed")
        assert failures > 0 and "Test case passed" not in question["output"], question["output"]
        # every failing check names the function to write, not an error deep inside the grader
        gaps = re.findall(r"NotImplementedError: (\w+): replace this line with your code", question["output"])
        assert len(gaps) == failures, question["output"]


# -- wrong answers --------------------------------------------------------------------------
def questions(name: str) -> tuple[list[str], dict[str, dict]]:
    """An instructor notebook read by its Otter markers: the code cells before the first question
    (the imports), and for each question (by name, in order) its answer cells and its checks, each
    check as (hidden, source)."""
    nb = nbformat.read(make_assignments.SOURCE / name / f"{name}.ipynb", as_version=4)
    setup, found, current, part = [], {}, None, None
    for cell in nb.cells:
        text = cell.source.strip()
        if cell.cell_type == "raw":
            if text.startswith("# BEGIN QUESTION"):
                current = re.search(r"^name:\s*(\S+)", text, re.M).group(1)
                found[current] = {"answer": [], "checks": []}
            elif text.startswith("# END QUESTION"):
                current = None
            elif text.startswith(("# BEGIN SOLUTION", "# BEGIN TESTS")):
                part = "answer" if "SOLUTION" in text else "checks"
            elif text.startswith(("# END SOLUTION", "# END TESTS")):
                part = None
        elif cell.cell_type == "code":
            if current is None and not found:
                setup.append(cell.source)
            elif current is not None and part == "answer":
                found[current]["answer"].append(cell.source)
            elif current is not None and part == "checks":
                found[current]["checks"].append(("hidden: true" in text.split("# END TEST CONFIG")[0] and
                                                 text.startswith('""" # BEGIN TEST CONFIG'), cell.source))
    return setup, found


def failed_checks(name: str, question: str, answer: str | None = None, stop: str | None = None) -> list[tuple[bool, str]]:
    """Run one question's checks in this process on the notebook's solutions, with `answer` (code
    that redefines the question's function) in place of its solution; (hidden, message) for each
    failed check. `stop="visible"` stops at the first failed visible check and skips the hidden
    ones; `stop="hidden"` runs every visible check and the hidden ones up to the first failure."""
    setup, found = questions(name)
    namespace: dict = {}
    for source in setup + [s for q in found.values() for s in q["answer"]] + ([answer] if answer else []):
        exec(source, namespace)
    checks = sorted(found[question]["checks"], key=lambda check: check[0])  # the visible ones first
    failed = []
    for hidden, source in checks:
        if stop == "visible" and (hidden or failed):
            break
        if stop == "hidden" and hidden and any(h for h, _ in failed):
            break
        try:
            exec(source, dict(namespace))
        except Exception as error:  # a check fails by raising, as under Otter
            failed.append((hidden, f"{type(error).__name__}: {error}"))
    return failed


#: Plausible wrong answers, by (assignment, question), for every question of the two newest
#: assignments and of 03_ddqn and 05_sac, and for 02_vae_loss's reconstruction term: the answer, and where it must be caught:
#: "visible" (a check the student sees fails) or "hidden" (every visible check passes it, and a
#: hidden check fails). Each answer redefines the question's function in the notebook's namespace.
WRONG = {
    ("00_task_reward", "speed"): {
        "no fold": ("visible", "def speed_term(speed, heading_error, limit=5.0):\n    return float(speed * np.cos(heading_error))"),
        "clipped at the limit": ("visible", "def speed_term(speed, heading_error, limit=5.0):\n    return float(min(speed * np.cos(heading_error), limit))"),
        "the speed folded, then projected": ("visible", "def speed_term(speed, heading_error, limit=5.0):\n    v = 2 * limit - speed if speed > limit else speed\n    return float(v * np.cos(heading_error))"),
        "the speed, not along the route": ("visible", "def speed_term(speed, heading_error, limit=5.0):\n    return float(2 * limit - speed if speed > limit else speed)"),
        "10 - r_v whatever the limit": ("hidden", "def speed_term(speed, heading_error, limit=5.0):\n    v = speed * np.cos(heading_error)\n    return float(10 - v if v > 5 else v)"),
        "limit=None not handled": ("hidden", "def speed_term(speed, heading_error, limit=5.0):\n    v = speed * np.cos(heading_error)\n    return float(2 * limit - v if v > limit else v)"),
        "folded on |r_v|": ("hidden", "def speed_term(speed, heading_error, limit=5.0):\n    v = speed * np.cos(heading_error)\n    return float(2 * limit - abs(v) if limit is not None and abs(v) > limit else v)"),
    },
    ("00_task_reward", "reward"): {
        "the printed sign of r_alpha": ("visible", "def tick_reward(speed, heading_error, steering, collided, route_distance, off_route_shape='discrete'):\n    return {'r_v': speed_term(speed, heading_error), 'r_alpha': 0.5 * steering**2, 'r_c': -10.0 if collided else 0.0, 'r_o': -1.0 if route_distance > 2 else 0.0, 'c': -0.1}"),
        "|alpha| for alpha^2": ("visible", "def tick_reward(speed, heading_error, steering, collided, route_distance, off_route_shape='discrete'):\n    return {'r_v': speed_term(speed, heading_error), 'r_alpha': -0.5 * abs(steering), 'r_c': -10.0 if collided else 0.0, 'r_o': -1.0 if route_distance > 2 else 0.0, 'c': -0.1}"),
        "no constant": ("visible", "def tick_reward(speed, heading_error, steering, collided, route_distance, off_route_shape='discrete'):\n    return {'r_v': speed_term(speed, heading_error), 'r_alpha': -0.5 * steering**2, 'r_c': -10.0 if collided else 0.0, 'r_o': -1.0 if route_distance > 2 else 0.0, 'c': 0.0}"),
        "the speed, not along the route": ("visible", "def tick_reward(speed, heading_error, steering, collided, route_distance, off_route_shape='discrete'):\n    return {'r_v': speed_term(speed, 0.0), 'r_alpha': -0.5 * steering**2, 'r_c': -10.0 if collided else 0.0, 'r_o': -1.0 if route_distance > 2 else 0.0, 'c': -0.1}"),
        "r_o from 2 m on": ("hidden", "def tick_reward(speed, heading_error, steering, collided, route_distance, off_route_shape='discrete'):\n    r = tick_solution(speed, heading_error, steering, collided, route_distance, off_route_shape)\n    if off_route_shape == 'discrete':\n        r['r_o'] = -1.0 if route_distance >= 2 else 0.0\n    return r"),
        "linear and quadratic in metres, not in D": ("hidden", "def tick_reward(speed, heading_error, steering, collided, route_distance, off_route_shape='discrete'):\n    r = tick_solution(speed, heading_error, steering, collided, route_distance, off_route_shape)\n    r['r_o'] = {'linear': -route_distance, 'quadratic': -route_distance**2}.get(off_route_shape, r['r_o'])\n    return r"),
        "an unknown shape taken as discrete": ("hidden", "def tick_reward(speed, heading_error, steering, collided, route_distance, off_route_shape='discrete'):\n    shape = off_route_shape if off_route_shape in ('linear', 'quadratic') else 'discrete'\n    return tick_solution(speed, heading_error, steering, collided, route_distance, shape)"),
    },
    ("00_task_reward", "checkpoint"): {
        "tolerance ignored": ("visible", "def checkpoint_reached(progress, distance, checkpoint_s, tolerance=4.5):\n    return int(np.sum(np.asarray(checkpoint_s) <= progress))"),
        "the index, not the count": ("visible", "def checkpoint_reached(progress, distance, checkpoint_s, tolerance=4.5):\n    return 0 if distance > tolerance else max(0, int(np.sum(np.asarray(checkpoint_s) <= progress)) - 1)"),
        "a numpy integer": ("visible", "def checkpoint_reached(progress, distance, checkpoint_s, tolerance=4.5):\n    return np.int64(0) if distance > tolerance else np.sum(np.asarray(checkpoint_s) <= progress)"),
        "4.5 m whatever the tolerance": ("visible", "def checkpoint_reached(progress, distance, checkpoint_s, tolerance=4.5):\n    return 0 if distance > 4.5 else int(np.sum(np.asarray(checkpoint_s) <= progress))"),
        "passed only beyond s_k": ("hidden", "def checkpoint_reached(progress, distance, checkpoint_s, tolerance=4.5):\n    return 0 if distance > tolerance else int(np.sum(np.asarray(checkpoint_s) < progress))"),
        "the tolerance itself off": ("hidden", "def checkpoint_reached(progress, distance, checkpoint_s, tolerance=4.5):\n    return 0 if distance >= tolerance else int(np.sum(np.asarray(checkpoint_s) <= progress))"),
    },
    ("03_ddqn", "target"): {
        "DQN's max": ("visible", "def double_dqn_target(r, s2, d, q_online, q_target, gamma=0.99):\n    with torch.no_grad():\n        return r + gamma * (1.0 - d) * q_target(s2).max(dim=1).values"),
        "no terminal mask": ("visible", "def double_dqn_target(r, s2, d, q_online, q_target, gamma=0.99):\n    with torch.no_grad():\n        return r + gamma * q_target(s2).gather(1, q_online(s2).argmax(dim=1, keepdim=True)).squeeze(1)"),
        "with its gradient": ("visible", "def double_dqn_target(r, s2, d, q_online, q_target, gamma=0.99):\n    return r + gamma * (1.0 - d) * q_target(s2).gather(1, q_online(s2).argmax(dim=1, keepdim=True)).squeeze(1)"),
    },
    ("03_ddqn", "probabilities"): {
        "uniform": ("visible", "def q_weighted_probabilities(q, temperature=1.0):\n    return np.full(len(q), 1.0 / len(q))"),
        "the raw Q values": ("visible", "def q_weighted_probabilities(q, temperature=1.0):\n    p = np.exp((np.asarray(q, float) - np.max(q)) / temperature)\n    return p / p.sum()"),
        "exp without the largest logit taken off": ("hidden", "def q_weighted_probabilities(q, temperature=1.0):\n    q = np.asarray(q, float)\n    if q.max() == q.min():\n        return np.full(q.size, 1.0 / q.size)\n    p = np.exp((q - q.min()) / (q.max() - q.min()) / temperature)\n    return p / p.sum()"),
    },
    ("03_ddqn", "explore"): {
        "uniform random actions": ("visible", "def explore(q, epsilon, rng, temperature=1.0):\n    return int(np.argmax(q)) if rng.random() >= epsilon else int(rng.integers(len(q)))"),
        "epsilon the greedy share": ("visible", "def explore(q, epsilon, rng, temperature=1.0):\n    return int(np.argmax(q)) if rng.random() < epsilon else int(rng.choice(len(q), p=q_weighted_probabilities(q, temperature)))"),
        "a numpy integer from the random draw": ("visible", "def explore(q, epsilon, rng, temperature=1.0):\n    return int(np.argmax(q)) if rng.random() >= epsilon else rng.choice(np.arange(len(q)), p=q_weighted_probabilities(q, temperature))"),
        "numpy's global generator": ("hidden", "def explore(q, epsilon, rng, temperature=1.0):\n    return int(np.argmax(q)) if np.random.random() >= epsilon else int(np.random.choice(len(q), p=q_weighted_probabilities(q, temperature)))"),
    },
    ("02_vae_loss", "nll"): {
        "from sigmoid, clamped by binary_cross_entropy": ("visible", "def reconstruction_nll(logits, images, object_weight=5.0):\n    w = 1.0 + (object_weight - 1.0) * object_mask(images).float()\n    return (F.binary_cross_entropy(torch.sigmoid(logits), images, reduction='none') * w).sum(dim=(1, 2, 3))"),
        "from sigmoid, with 1e-7 in the logs": ("visible", "def reconstruction_nll(logits, images, object_weight=5.0):\n    p = torch.sigmoid(logits)\n    w = 1.0 + (object_weight - 1.0) * object_mask(images).float()\n    return (-(images * torch.log(p + 1e-7) + (1 - images) * torch.log(1 - p + 1e-7)) * w).sum(dim=(1, 2, 3))"),
        "vehicle pixels unweighted": ("visible", "def reconstruction_nll(logits, images, object_weight=5.0):\n    return F.binary_cross_entropy_with_logits(logits, images, reduction='none').sum(dim=(1, 2, 3))"),
        "averaged, not summed": ("visible", "def reconstruction_nll(logits, images, object_weight=5.0):\n    w = 1.0 + (object_weight - 1.0) * object_mask(images).float()\n    return (F.binary_cross_entropy_with_logits(logits, images, reduction='none') * w).mean(dim=(1, 2, 3))"),
    },
    ("05_sac", "q_loss"): {
        "one critic only": ("visible", "def q_loss(q1, q2, v_target, s, a, r, s2, d, gamma: float = 0.99):\n    with torch.no_grad():\n        q_hat = r + gamma * (1.0 - d) * v_target(s2)\n    return 0.5 * ((q1(s, a) - q_hat) ** 2).mean()"),
        "no terminal mask": ("visible", "def q_loss(q1, q2, v_target, s, a, r, s2, d, gamma: float = 0.99):\n    with torch.no_grad():\n        q_hat = r + gamma * v_target(s2)\n    return 0.5 * ((q1(s, a) - q_hat) ** 2).mean() + 0.5 * ((q2(s, a) - q_hat) ** 2).mean()"),
        "a target with gradient": ("visible", "def q_loss(q1, q2, v_target, s, a, r, s2, d, gamma: float = 0.99):\n    q_hat = r + gamma * (1.0 - d) * v_target(s2)\n    return 0.5 * ((q1(s, a) - q_hat) ** 2).mean() + 0.5 * ((q2(s, a) - q_hat) ** 2).mean()"),
        "no 1/2": ("visible", "def q_loss(q1, q2, v_target, s, a, r, s2, d, gamma: float = 0.99):\n    with torch.no_grad():\n        q_hat = r + gamma * (1.0 - d) * v_target(s2)\n    return ((q1(s, a) - q_hat) ** 2).mean() + ((q2(s, a) - q_hat) ** 2).mean()"),
        "the smaller critic regressed": ("visible", "def q_loss(q1, q2, v_target, s, a, r, s2, d, gamma: float = 0.99):\n    with torch.no_grad():\n        q_hat = r + gamma * (1.0 - d) * v_target(s2)\n    return ((torch.minimum(q1(s, a), q2(s, a)) - q_hat) ** 2).mean()"),
    },
    ("05_sac", "v_loss"): {
        "the larger critic": ("visible", "def v_loss(v, q1, q2, s, a_new, log_pi, alpha: float = 0.2):\n    with torch.no_grad():\n        v_hat = torch.maximum(q1(s, a_new), q2(s, a_new)) - alpha * log_pi\n    return 0.5 * ((v(s) - v_hat) ** 2).mean()"),
        "the entropy bonus with the wrong sign": ("visible", "def v_loss(v, q1, q2, s, a_new, log_pi, alpha: float = 0.2):\n    with torch.no_grad():\n        v_hat = torch.minimum(q1(s, a_new), q2(s, a_new)) + alpha * log_pi\n    return 0.5 * ((v(s) - v_hat) ** 2).mean()"),
        "a target with gradient": ("visible", "def v_loss(v, q1, q2, s, a_new, log_pi, alpha: float = 0.2):\n    v_hat = torch.minimum(q1(s, a_new), q2(s, a_new)) - alpha * log_pi\n    return 0.5 * ((v(s) - v_hat) ** 2).mean()"),
        "alpha fixed at 0.2": ("hidden", "def v_loss(v, q1, q2, s, a_new, log_pi, alpha: float = 0.2):\n    with torch.no_grad():\n        v_hat = torch.minimum(q1(s, a_new), q2(s, a_new)) - 0.2 * log_pi\n    return 0.5 * ((v(s) - v_hat) ** 2).mean()"),
    },
    ("05_sac", "policy_loss"): {
        "the first critic only": ("visible", "def policy_loss(q1, q2, s, a_new, log_pi, alpha: float = 0.2):\n    return (alpha * log_pi - q1(s, a_new)).mean()"),
        "the larger critic": ("visible", "def policy_loss(q1, q2, s, a_new, log_pi, alpha: float = 0.2):\n    return (alpha * log_pi - torch.maximum(q1(s, a_new), q2(s, a_new))).mean()"),
        "log pi detached": ("visible", "def policy_loss(q1, q2, s, a_new, log_pi, alpha: float = 0.2):\n    return (alpha * log_pi.detach() - torch.minimum(q1(s, a_new), q2(s, a_new))).mean()"),
        "summed, not averaged": ("visible", "def policy_loss(q1, q2, s, a_new, log_pi, alpha: float = 0.2):\n    return (alpha * log_pi - torch.minimum(q1(s, a_new), q2(s, a_new))).sum()"),
        "alpha fixed at 0.2": ("hidden", "def policy_loss(q1, q2, s, a_new, log_pi, alpha: float = 0.2):\n    return (0.2 * log_pi - torch.minimum(q1(s, a_new), q2(s, a_new))).mean()"),
    },
    ("06_statistics", "share"): {
        "episodes pooled": ("visible", "def checkpoint_share(checkpoints, k):\n    return float(np.mean(np.concatenate([np.asarray(c) for c in checkpoints]) >= k))"),
        "ending at k, not reaching it": ("visible", "def checkpoint_share(checkpoints, k):\n    return float(np.mean([np.mean(np.asarray(c) == k) for c in checkpoints]))"),
        "beyond k": ("visible", "def checkpoint_share(checkpoints, k):\n    return float(np.mean([np.mean(np.asarray(c) > k) for c in checkpoints]))"),
        "numpy arrays only": ("hidden", "def checkpoint_share(checkpoints, k):\n    return float(np.mean([(c >= k).mean() for c in checkpoints]))"),
        "the median of the seeds": ("hidden", "def checkpoint_share(checkpoints, k):\n    return float(np.median([np.mean(np.asarray(c) >= k) for c in checkpoints]))"),
    },
    ("06_statistics", "wilson"): {
        "the normal (Wald) interval": ("visible", "def wilson(successes, n, z=Z95):\n    p = successes / n\n    h = z * np.sqrt(p * (1 - p) / n)\n    return (max(0.0, p - h), min(1.0, p + h))"),
        "z of 90 %": ("visible", "def wilson(successes, n, z=1.6448536269514722):\n    return wilson_solution(successes, n, z)"),
        "z fixed inside": ("visible", "def wilson(successes, n, z=Z95):\n    return wilson_solution(successes, n, 1.96)"),
        "no z^2 / 4n^2": ("visible", "def wilson(successes, n, z=Z95):\n    p = successes / n\n    d = 1 + z**2 / n\n    c, h = (p + z**2 / (2 * n)) / d, z * np.sqrt(p * (1 - p) / n) / d\n    return (max(0.0, c - h), min(1.0, c + h))"),
        "z rounded to 1.96": ("visible", "def wilson(successes, n, z=1.96):\n    return wilson_solution(successes, n, z)"),
        "the formula's bounds as they come": ("hidden", "def wilson(successes, n, z=Z95):\n    p = successes / n\n    d = 1 + z**2 / n\n    c, h = (p + z**2 / (2 * n)) / d, z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / d\n    return (float(c - h), float(c + h))"),
        "clipped, not exact at 0 and n": ("hidden", "def wilson(successes, n, z=Z95):\n    p = successes / n\n    d = 1 + z**2 / n\n    c, h = (p + z**2 / (2 * n)) / d, z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / d\n    return (max(0.0, float(c - h)), min(1.0, float(c + h)))"),
    },
    ("06_statistics", "bootstrap"): {
        "one level: the episodes pooled": ("visible", "def two_level_interval(outcomes, resamples=10_000, seed=0):\n    x = np.concatenate([np.asarray(o, float) for o in outcomes])\n    if len(outcomes) == 1:\n        return (float(x.mean()), *wilson(int(x.sum()), x.size))\n    m = np.random.default_rng(seed).binomial(x.size, x.mean(), size=resamples) / x.size\n    return (float(x.mean()), float(np.percentile(m, 2.5)), float(np.percentile(m, 97.5)))"),
        "the episodes alone, within each seed": ("visible", "def two_level_interval(outcomes, resamples=10_000, seed=0):\n    k = np.array([np.sum(o) for o in outcomes]); n = np.array([len(o) for o in outcomes])\n    if len(n) == 1:\n        return (k[0] / n[0], *wilson(int(k[0]), int(n[0])))\n    m = (np.random.default_rng(seed).binomial(n, k / n, size=(resamples, len(n))) / n).mean(axis=1)\n    return (float(np.mean(k / n)), float(np.percentile(m, 2.5)), float(np.percentile(m, 97.5)))"),
        "not seeded": ("visible", "def two_level_interval(outcomes, resamples=10_000, seed=0):\n    return bootstrap_solution(outcomes, resamples, int(np.random.default_rng().integers(2**31)))"),
        "a bootstrap for one seed too": ("visible", "def two_level_interval(outcomes, resamples=10_000, seed=0):\n    return bootstrap_solution(list(outcomes) * 2, resamples, seed) if len(outcomes) == 1 else bootstrap_solution(outcomes, resamples, seed)"),
        "one level: the seeds' shares alone": ("hidden", "def two_level_interval(outcomes, resamples=10_000, seed=0):\n    s = np.array([np.mean(o) for o in outcomes])\n    if len(s) == 1:\n        return (float(s[0]), *wilson(int(np.sum(outcomes[0])), len(outcomes[0])))\n    m = s[np.random.default_rng(seed).integers(0, len(s), size=(resamples, len(s)))].mean(axis=1)\n    return (float(s.mean()), float(np.percentile(m, 2.5)), float(np.percentile(m, 97.5)))"),
        "the drawn episodes pooled": ("hidden", "def two_level_interval(outcomes, resamples=10_000, seed=0):\n    k = np.array([np.sum(o) for o in outcomes]); n = np.array([len(o) for o in outcomes])\n    if len(n) == 1:\n        return (k[0] / n[0], *wilson(int(k[0]), int(n[0])))\n    rng = np.random.default_rng(seed)\n    d = rng.integers(0, len(n), size=(resamples, len(n)))\n    m = rng.binomial(n[d], k[d] / n[d]).sum(axis=1) / n[d].sum(axis=1)\n    return (float(np.mean(k / n)), float(np.percentile(m, 2.5)), float(np.percentile(m, 97.5)))"),
        "the 5th and 95th percentiles": ("hidden", "def two_level_interval(outcomes, resamples=10_000, seed=0):\n    k = np.array([np.sum(o) for o in outcomes]); n = np.array([len(o) for o in outcomes])\n    if len(n) == 1:\n        return (k[0] / n[0], *wilson(int(k[0]), int(n[0])))\n    rng = np.random.default_rng(seed)\n    d = rng.integers(0, len(n), size=(resamples, len(n)))\n    m = (rng.binomial(n[d], k[d] / n[d]) / n[d]).mean(axis=1)\n    return (float(np.mean(k / n)), float(np.percentile(m, 5)), float(np.percentile(m, 95)))"),
    },
}
#: The solutions under another name, for wrong answers that change one part of them.
SOLUTION_ALIASES = "tick_solution = globals().get('tick_reward')\nwilson_solution = globals().get('wilson')\nbootstrap_solution = globals().get('two_level_interval')\n"


@pytest.mark.slow
@pytest.mark.parametrize("name, question", sorted(WRONG))
def test_solutions_pass_every_check_here(name, question):
    """The checks run in this process as under Otter: the solutions fail none of them."""
    assert failed_checks(name, question) == []


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # a wrong answer may overflow
@pytest.mark.parametrize("name, question, label", sorted((n, q, label) for (n, q), answers in WRONG.items() for label in answers))
def test_wrong_answer_is_caught(name, question, label):
    where, answer = WRONG[name, question][label]
    failed = failed_checks(name, question, SOLUTION_ALIASES + answer, stop=where)
    visible = [message for hidden, message in failed if not hidden]
    if where == "visible":
        assert visible, f"{name} {question}: {label!r} passes every visible check"
    else:
        assert not visible, f"{name} {question}: {label!r} should pass the visible checks, fails {visible}"
        assert failed, f"{name} {question}: {label!r} passes every check, hidden ones too"


def test_every_new_question_has_wrong_answers():
    for name in ("00_task_reward", "06_statistics"):
        for question in questions(name)[1]:
            hidden = [where for where in WRONG.get((name, question), {}).values() if where[0] == "hidden"]
            assert len(WRONG.get((name, question), {})) >= 3 and hidden, (name, question)
