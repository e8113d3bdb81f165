import pytest

from generators.plan import GenerateConfig, empty_splits, make_plan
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


def test_a_split_by_subject_keeps_every_subject_whole():
    ids = [f"s{i // 4:02d}-take{i % 4}" for i in range(80)]                 # 20 subjects x 4 takes
    groups = {s: s.split("-")[0] for s in ids}
    a = assign_splits(ids, (0.8, 0.1, 0.1), seed=3, groups=groups)
    split_of_subject = {}
    for seq, split in a.items():
        split_of_subject.setdefault(groups[seq], set()).add(split)
    assert all(len(v) == 1 for v in split_of_subject.values())
    subjects = [next(iter(v)) for v in split_of_subject.values()]
    assert [subjects.count(s) for s in ("train", "val", "test")] == [16, 2, 2]   # the ratios count subjects
    assert assign_splits(list(reversed(ids)), (0.8, 0.1, 0.1), seed=3, groups=groups) == a


def _design(count: int, seed: int):
    from collections import defaultdict

    from generators.motion.procedural import procedural_sequence

    types, performers = defaultdict(set), defaultdict(set)
    for i in range(count):
        clip = procedural_sequence(i, count, seed)
        types[clip.subject_id].add(clip.label)
        performers[clip.label].add(clip.subject_id)
    return types, performers


@pytest.mark.slow
def test_procedural_subjects_and_motion_types_are_independent():
    """Before protocol 1.3.0 subject = i % 50 and type = i % 10 tied each subject to one type.
    Now every subject performs several distinct types and every type has several performers."""
    for count, seed in ((40, 0), (200, 1)):
        types, performers = _design(count, seed)
        assert len(types) == count // 4
        assert all(len(t) == 4 for t in types.values())                      # 4 clips, 4 distinct types
        assert len(performers) == 10 and min(len(p) for p in performers.values()) >= 2
    types0, _ = _design(200, 0)
    types1, _ = _design(200, 1)
    assert types0 != types1                                                  # the design is seeded


def test_synthetic_splits_share_no_subject_and_no_subject_motion_pair():
    from dataset.leakage import leakage_report
    from generators.motion.procedural import procedural_sequence

    clips = [procedural_sequence(i, 200, 1) for i in range(200)]
    a = assign_splits([c.sequence_id for c in clips], (0.9, 0.05, 0.05), 1, {c.sequence_id: c.subject_id for c in clips})
    report = leakage_report([a[c.sequence_id] for c in clips], [c.sequence_id for c in clips],
                            [c.subject_id for c in clips], [c.label for c in clips], "subject")
    assert report.problems() == [] and report.subjects_in_several_splits == ()
    assert report.test_sequences == 8 and report.test_pairs_seen_in_train == 0
    by_sequence = assign_splits([c.sequence_id for c in clips], (0.9, 0.05, 0.05), 1)
    sequence_split = leakage_report([by_sequence[c.sequence_id] for c in clips], [c.sequence_id for c in clips],
                                    [c.subject_id for c in clips], [c.label for c in clips], "sequence")
    assert sequence_split.problems() == [] and len(sequence_split.subjects_in_several_splits) > 5


def test_a_split_left_empty_is_named_with_the_flags_that_fill_it(anny_body):
    """Three subjects fill three splits; one subject leaves val and test empty, and the line
    says so; split by sequence the hint does not offer --split-by sequence again."""
    assert empty_splits(make_plan(GenerateConfig(sequences=9, frames_per_sequence=1, split_ratios=(0.6, 0.2, 0.2)),
                                  anny_body)) is None
    line = empty_splits(make_plan(GenerateConfig(sequences=2, frames_per_sequence=1), anny_body))
    assert line.startswith("warning: split val and test will be empty: 1 subject split whole") and "--split-by" in line
    by_sequence = empty_splits(make_plan(GenerateConfig(sequences=2, frames_per_sequence=1, split_by="sequence",
                                                        split_ratios=(0.5, 0.5, 0)), anny_body))
    assert by_sequence is None
    one = empty_splits(make_plan(GenerateConfig(sequences=1, frames_per_sequence=1, split_by="sequence"), anny_body))
    assert "1 sequence split whole" in one and "--split-by" not in one
