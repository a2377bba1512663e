"""Minari side of the dataset conformance test (Minari 0.5, HDF5 storage).

  minari_ref.py read ROOT DATASET_ID
      load the dataset with minari.load_dataset (MINARI_DATASETS_PATH=ROOT)
      and print its summary
  minari_ref.py write ROOT DATASET_ID EPISODES SEED
      write a dataset of EPISODES random pendulum-p-shaped episodes (obs 2,
      action 1) with Minari's own create_dataset_from_buffers, then print
      the summary of what was written

Summary: `dataset EPISODES STEPS OBS_DIM ACT_DIM`, then per episode
`episode ID T` followed by lines `obs ...`, `action ...`, `reward ...`,
`terminated ...`, `truncated ...` (flattened arrays, floats as repr).
"""

import os
import sys
import warnings

from episodes import fmt


def summary(dataset):
    print(f"dataset {dataset.total_episodes} {dataset.total_steps} "
          f"{dataset.observation_space.shape[0]} {dataset.action_space.shape[0]}")
    for ep in dataset.iterate_episodes():
        print(f"episode {ep.id} {len(ep.rewards)}")
        print("obs", fmt(ep.observations.reshape(-1)))
        print("action", fmt(ep.actions.reshape(-1)))
        print("reward", fmt(ep.rewards))
        print("terminated", fmt(ep.terminations.astype(float)))
        print("truncated", fmt(ep.truncations.astype(float)))


def main():
    cmd, root, dataset_id = sys.argv[1], sys.argv[2], sys.argv[3]
    os.environ["MINARI_DATASETS_PATH"] = root
    warnings.filterwarnings("ignore")  # Minari's advice on metadata a test does not need
    import minari  # after the path is set
    if cmd == "write":
        import gymnasium as gym
        import numpy as np
        from minari.data_collector import EpisodeBuffer
        episodes, seed = int(sys.argv[4]), int(sys.argv[5])
        rng = np.random.default_rng(seed)
        buffers = []
        for i in range(episodes):
            t = int(rng.integers(3, 12))
            term = [False] * t
            trunc = [False] * t
            (term if i % 2 else trunc)[-1] = True
            buffers.append(EpisodeBuffer(
                id=i,
                observations=rng.uniform(-1, 1, (t + 1, 2)).astype(np.float32),
                actions=rng.uniform(-2, 2, (t, 1)).astype(np.float32),
                rewards=list(rng.normal(size=t)),
                terminations=term,
                truncations=trunc,
            ))
        minari.create_dataset_from_buffers(
            dataset_id, buffers,
            observation_space=gym.spaces.Box(-1.0, 1.0, (2,), np.float32),
            action_space=gym.spaces.Box(-2.0, 2.0, (1,), np.float32),
            algorithm_name="random", data_format="hdf5")
    summary(minari.load_dataset(dataset_id))


if __name__ == "__main__":
    main()
