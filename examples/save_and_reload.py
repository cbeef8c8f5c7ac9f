"""Save an MDP, demonstrations and results, reload them, and check they are the same.

    python examples/save_and_reload.py [--out DIR]

Every file is an ``.npz`` with a JSON header and a sha256 checksum verified on load (a damaged or
edited file raises safeopt.errors.DataError naming it), written atomically. The saved MDP and
demonstrations are what ``safeopt imitate --mdp FILE --demos FILE`` reads. Default ``--out``:
``safeopt-examples/saved`` in the system's temporary folder, never the checkout.
"""

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from safeopt.envs import GridWorld
from safeopt.imitation import imitate_l1, sample_trajectories, state_features
from safeopt.mdp import solve_dual_lp
from safeopt.persistence import load, load_demonstrations, load_mdp, load_result, save

DEFAULT_OUT = Path(tempfile.gettempdir()) / "safeopt-examples" / "saved"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    args = parser.parse_args(argv)

    grid = GridWorld()
    mdp = grid.to_mdp(grid.random_reward(np.random.default_rng(0)))
    lp = solve_dual_lp(mdp)  # the optimal policy, with its certificate
    demos = sample_trajectories(mdp, lp.policy, 50, rng=np.random.default_rng(1))
    res = imitate_l1(mdp, demos, state_features(mdp))

    files = {name: save(args.out / f"{name}.npz", obj)
             for name, obj in (("mdp", mdp), ("demos", demos), ("plan", lp), ("imitation", res),
                               ("policy", res.policy))}
    for name, path in files.items():
        print(f"saved {name:9s} -> {path} ({path.stat().st_size} bytes)")

    mdp2 = load_mdp(files["mdp"])
    demos2 = load_demonstrations(files["demos"], mdp2)  # checked against the MDP
    lp2, res2 = load_result(files["plan"]), load_result(files["imitation"])
    policy2 = load(files["policy"])
    print("reloaded:", mdp2)
    print("         ", res2)
    same = ((mdp2.P != mdp.P).nnz == 0 and np.array_equal(mdp2.R, mdp.R) and len(demos2) == len(demos)
            and lp2.certificate == lp.certificate and res2.objective == res.objective
            and np.array_equal(policy2, res.policy) and res2.value(mdp2) == res.value(mdp))
    print("identical after reloading:", same)
    print(f"next: safeopt imitate --mdp {files['mdp']} --demos {files['demos']}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
