"""The closed vocabulary of the cell's language: task and sub-goal instructions, verbs, and the answer markers.

Words are lower-case and split on whitespace; the vocabulary is stored with every checkpoint (a
model trained on one vocabulary never reads token ids of another).
"""
from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np

PAD, BOS, EOS, UNK, Q_CURRENT, Q_NEXT = "<pad>", "<bos>", "<eos>", "<unk>", "<q_current>", "<q_next>"
SPECIAL_TOKENS = (PAD, BOS, EOS, UNK, Q_CURRENT, Q_NEXT)
# Value refinement's positive-interaction label b_t, appended to the instruction as a literal word (the paper's
# "prompt-level conditioning"); a vocabulary has it only once a refinement has trained it (guided_vocabulary).
POSITIVE_TAG = "<positive>"


def words(text: str) -> list[str]:
    return text.lower().split()


def build_vocabulary(texts: Iterable[str]) -> tuple[str, ...]:
    """The special tokens, then every word of ``texts`` in sorted order."""
    found = sorted({w for text in texts for w in words(text)} - set(SPECIAL_TOKENS))
    return SPECIAL_TOKENS + tuple(found)


def task_vocabulary() -> tuple[str, ...]:
    """The vocabulary of the task suite: every task's and sub-goal's instruction, the verbs and "done"."""
    from facet0_policy.data.sampling import DONE_INSTRUCTION  # noqa: PLC0415 (the task suite: only when a model is built)
    from facet0_sim.tasks import TASKS  # noqa: PLC0415 (as above)
    from facet0_sim.tasks.spec import VERBS  # noqa: PLC0415 (as above)

    texts = [DONE_INSTRUCTION, *VERBS]
    for name in TASKS.names():
        spec = TASKS.get(name)
        texts += [spec.instruction, *(g.instruction for g in spec.subgoals)]
    return build_vocabulary(texts)


def guided_vocabulary(vocabulary: Sequence[str]) -> tuple[str, ...]:
    """``vocabulary`` with POSITIVE_TAG appended (unchanged if it has it): the ids of every other word stay."""
    return tuple(vocabulary) if POSITIVE_TAG in vocabulary else (*vocabulary, POSITIVE_TAG)


def tagged(instruction: str) -> str:
    """The instruction of the guided branch: ``instruction`` with the positive tag appended."""
    return f"{instruction} {POSITIVE_TAG}"


class Tokenizer:
    """Words <-> ids over a fixed vocabulary; unknown words map to ``<unk>``.

    Args:
        vocabulary: the tokens, ``SPECIAL_TOKENS`` first.
    """

    def __init__(self, vocabulary: Sequence[str]) -> None:
        if tuple(vocabulary[: len(SPECIAL_TOKENS)]) != SPECIAL_TOKENS:
            raise ValueError(f"vocabulary must start with {SPECIAL_TOKENS}")
        self.vocabulary = tuple(vocabulary)
        self.index = {w: i for i, w in enumerate(self.vocabulary)}

    def __len__(self) -> int:
        return len(self.vocabulary)

    def ids(self, text: str) -> list[int]:
        return [self.index.get(w, self.index[UNK]) for w in words(text)]

    def encode(self, text: str, length: int) -> np.ndarray:
        """(length,) int64, the words of ``text`` padded (or cut) to ``length``; a trailing POSITIVE_TAG is never
        the word cut (it replaces the last word that fits)."""
        ids = self.ids(text)
        if len(ids) > length and words(text)[-1] == POSITIVE_TAG:
            ids = ids[: length - 1] + ids[-1:]
        return pad(ids, length)

    def answer(self, current: str, following: str, length: int) -> np.ndarray:
        """(length,) int64, the answer sequence ``<bos> <q_current> current <q_next> next <eos>``, padded."""
        sequence = [self.index[BOS], self.index[Q_CURRENT], *self.ids(current), self.index[Q_NEXT],
                    *self.ids(following), self.index[EOS]]
        return pad(sequence, length)

    def decode(self, ids: Iterable[int]) -> str:
        return " ".join(self.vocabulary[i] for i in ids if self.vocabulary[i] != PAD)


def pad(ids: Sequence[int], length: int) -> np.ndarray:
    out = np.zeros(length, np.int64)  # PAD is id 0
    out[: min(len(ids), length)] = ids[:length]
    return out
