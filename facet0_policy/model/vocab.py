"""The closed vocabulary of the cell's language: task and sub-goal instructions, verbs, and the answer markers.

Words are lower-case and split on whitespace; the vocabulary is stored with every checkpoint (a
model trained on one vocabulary never reads token ids of another).
"""
from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np

PAD, BOS, EOS, UNK, Q_CURRENT, Q_NEXT = "<pad>", "<bos>", "<eos>", "<unk>", "<q_current>", "<q_next>"
SPECIAL_TOKENS = (PAD, BOS, EOS, UNK, Q_CURRENT, Q_NEXT)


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
        """(length,) int64, the words of ``text`` padded (or cut) to ``length``."""
        return pad(self.ids(text), length)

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
