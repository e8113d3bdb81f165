from generators.splits import assign_splits, split_counts


def test_counts_and_determinism():
    ids = [f"seq{i:03d}" for i in range(100)]
    a = assign_splits(ids, (0.9, 0.05, 0.05), seed=7)
    assert sorted(a) == sorted(ids)
    assert [list(a.values()).count(s) for s in ("train", "val", "test")] == [90, 5, 5]
    assert assign_splits(list(reversed(ids)), (0.9, 0.05, 0.05), seed=7) == a
    assert assign_splits(ids, (0.9, 0.05, 0.05), seed=8) != a


def test_small_sets_keep_a_sequence_in_each_split():
    assert split_counts(3, (0.9, 0.05, 0.05)) == (1, 1, 1)
    assert split_counts(2, (0.9, 0.05, 0.05)) == (1, 1, 0)
    assert split_counts(1, (0.9, 0.05, 0.05)) == (1, 0, 0)
    assert split_counts(10, (1.0, 0.0, 0.0)) == (10, 0, 0)


def test_selected_frames_are_distinct_and_one_per_stretch():
    import numpy as np

    from generators.plan import select_frames

    for num_frames in range(6, 200):
        for seed in range(5):
            frames = select_frames(num_frames, 5, np.random.default_rng(seed))
            assert len(set(frames.tolist())) == 5 and (np.diff(frames) > 0).all()
            assert frames.min() >= 0 and frames.max() < num_frames
    assert select_frames(3, 5, np.random.default_rng(0)).tolist() == [0, 1, 2]


def test_a_test_only_dataset_puts_every_sequence_in_test():
    from generators.splits import split_counts

    assert split_counts(1, (0.0, 0.0, 1.0)) == (0, 0, 1)
    assert split_counts(7, (0.0, 0.0, 1.0)) == (0, 0, 7)
    assert split_counts(1, (0.9, 0.05, 0.05)) == (1, 0, 0)
