"""How a dataset's splits share sequences, subjects and (subject, motion) pairs.

A split that keeps sequences whole (the paper's CMU protocol) still lets a performer's other
takes sit in train; a split that keeps subjects whole does not. :func:`leakage_report`
measures both from the manifest columns, so ``validate`` can fail a subject-split dataset in
which a subject crosses splits, and report the overlap of a sequence-split one.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class LeakageReport:
    """Counts over a manifest's rows (one row per sample; every count is over distinct ids).

    ``sequences_in_several_splits`` / ``subjects_in_several_splits``: ids found in more than one
    split. ``test_pairs_seen_in_train``: test sequences whose (subject, motion type) pair is also
    performed in train. ``motion_types_per_subject`` / ``subjects_per_motion_type``: (min, max).
    """

    split_by: str
    sequences_in_several_splits: tuple[str, ...]
    subjects_in_several_splits: tuple[str, ...]
    test_sequences: int
    test_pairs_seen_in_train: int
    motion_types_per_subject: tuple[int, int]
    subjects_per_motion_type: tuple[int, int]

    def problems(self) -> list[str]:
        """What breaks the split's promise: a sequence in two splits always; a subject in two
        splits where the dataset is split by subject."""
        out = [f"split leakage: sequence {s} is in several splits" for s in self.sequences_in_several_splits]
        if self.split_by == "subject":
            out += [f"subject leakage: subject {s} is in several splits" for s in self.subjects_in_several_splits]
        return out

    def summary(self) -> str:
        return (f"split by {self.split_by}: {len(self.subjects_in_several_splits)} subjects in more than one split; "
                f"{self.test_pairs_seen_in_train} of {self.test_sequences} test sequences have their (subject, motion) "
                f"pair in train; motion types per subject {self.motion_types_per_subject[0]}-"
                f"{self.motion_types_per_subject[1]}, subjects per motion type {self.subjects_per_motion_type[0]}-"
                f"{self.subjects_per_motion_type[1]}")

    def to_dict(self) -> dict:
        return asdict(self)


def leakage_report(split: list[str], sequence: list[str], subject: list[str], motion: list[str],
                   split_by: str) -> LeakageReport:
    """The report for manifest columns of equal length (one entry per sample)."""
    splits_of_sequence, splits_of_subject = defaultdict(set), defaultdict(set)
    types_of, subjects_of = defaultdict(set), defaultdict(set)
    pairs = defaultdict(set)                       # split -> {(subject, motion)}
    test_sequences = {}
    for sp, seq, sub, mo in zip(split, sequence, subject, motion):
        splits_of_sequence[seq].add(sp)
        splits_of_subject[sub].add(sp)
        types_of[sub].add(mo)
        subjects_of[mo].add(sub)
        pairs[sp].add((sub, mo))
        if sp == "test":
            test_sequences[seq] = (sub, mo)

    def span(groups: dict) -> tuple[int, int]:
        sizes = [len(v) for v in groups.values()] or [0]
        return min(sizes), max(sizes)

    return LeakageReport(
        split_by=split_by,
        sequences_in_several_splits=tuple(sorted(s for s, v in splits_of_sequence.items() if len(v) > 1)),
        subjects_in_several_splits=tuple(sorted(s for s, v in splits_of_subject.items() if len(v) > 1)),
        test_sequences=len(test_sequences),
        test_pairs_seen_in_train=sum(pair in pairs["train"] for pair in test_sequences.values()),
        motion_types_per_subject=span(types_of),
        subjects_per_motion_type=span(subjects_of))


def source_family(card: dict) -> str:
    """The namespace in which a dataset's subject and sequence ids name real things: the same
    CMU performer is in ``cmu`` (AMASS) and ``cmu-mocap``; a procedural subject is one seeded
    body, the same in every synthetic dataset of that seed."""
    name = card["name"]
    if name == "synthetic":
        return f"procedural/seed={card['seed']}"
    return {"cmu-mocap": "cmu", "hdm05-mocap": "hdm05"}.get(name, name)


def identity_of(card: dict, rows: dict, split: str) -> dict:
    """What a split is made of, as a training record or a leakage check needs it: the dataset's
    name, version and content hash, the split and what it keeps whole, and the sorted keys
    (``family/id``) of its sequences and subjects. ``rows``: the manifest's ``split``,
    ``sequence_id`` and ``subject`` columns."""
    family = source_family(card)
    picked = [i for i, s in enumerate(rows["split"]) if s == split]
    return {"name": card["name"], "version": card["version"], "content_hash": card["content_hash"], "split": split,
            "split_by": card["config"].get("split_by", "sequence"),
            "sequences": sorted({f"{family}/{rows['sequence_id'][i]}" for i in picked}),
            "subjects": sorted({f"{family}/{rows['subject'][i]}" for i in picked})}


def training_overlap(training: dict | None, evaluated: dict) -> str | None:
    """Why a method trained on ``training`` may not be scored on the ``evaluated`` split (both
    as :func:`dataset.reader.split_identity` gives them), or None when it may.

    A shared sequence always forbids it. A shared subject forbids it too, except under the
    paper's sequence split: a model trained on the train split of the very dataset it is
    scored on, when that dataset is split by sequence, is meant to see the test performers'
    other takes. A training record that lists no sequences can only be cleared for the
    dataset it names (whose splits ``validate`` checks).
    """
    if not training:
        return None
    what = f"{training.get('name')} {training.get('version')} ({str(training.get('content_hash'))[:12]}...)"
    own = training.get("content_hash") == evaluated["content_hash"]
    if "sequences" not in training or "subjects" not in training:
        if own and training.get("split", "train") != evaluated["split"]:
            return None
        return (f"its training data, {what}, lists no sequences or subjects, so leakage into {evaluated['name']} "
                f"{evaluated['version']} {evaluated['split']} cannot be ruled out; retrain on this dataset's train split")
    sequences = sorted(set(training["sequences"]) & set(evaluated["sequences"]))
    if sequences:
        return (f"it was trained on {len(sequences)} of the {len(evaluated['sequences'])} sequences of "
                f"{evaluated['name']} {evaluated['version']} {evaluated['split']} (e.g. {sequences[0]}), from {what}")
    subjects = sorted(set(training["subjects"]) & set(evaluated["subjects"]))
    if subjects and not (own and evaluated.get("split_by") == "sequence"):
        return (f"its training data {what} shares {len(subjects)} of the {len(evaluated['subjects'])} subjects of "
                f"{evaluated['name']} {evaluated['version']} {evaluated['split']} (e.g. {subjects[0]}); train and "
                "test on one dataset's splits, or on datasets of other seeds")
    return None
