"""A word-level text tokenizer built offline from the prompt templates and the dataset's instructions.

Id layout (vocab_size V): 0 <pad>, 1 <unk>, 2 <s>, 3 </s>, 4 <image>, then the words, then unused
ids up to V - n_action_bins, then the n_action_bins ids reserved for action bins (OpenVLA maps
actions onto the last ids of the vocabulary).
"""

from __future__ import annotations

from pathlib import Path

from tokenizers import Tokenizer, models, normalizers, pre_tokenizers

from vista_exp.errors import VistaError
from vista_exp.fileio import atomic_path, read_json, write_json

SPECIALS = ["<pad>", "<unk>", "<s>", "</s>", "<image>"]
NEWLINE = "⏎"  # a symbol, so the whitespace pre-tokenizer keeps the prompt's line break as a token
FILE = "tokenizer.json"


class WordTokenizer:
    """Encode prompts to ids; the interface the sample code needs from any text tokenizer."""

    def __init__(self, tokenizer: Tokenizer, vocab_size: int, n_action_bins: int):
        self._tok = tokenizer
        self.vocab_size = int(vocab_size)
        self.n_action_bins = int(n_action_bins)
        ids = {s: tokenizer.token_to_id(s) for s in SPECIALS}
        self.pad_id, self.unk_id, self.bos_id, self.eos_id, self.image_id = (ids[s] for s in SPECIALS)
        if tokenizer.get_vocab_size() > self.vocab_size - self.n_action_bins:
            raise VistaError(
                f"{tokenizer.get_vocab_size()} words do not fit below the {n_action_bins} action ids of a {vocab_size}-id vocabulary",
                "raise model.vocab_size",
            )

    @staticmethod
    def _pipeline(tok: Tokenizer) -> Tokenizer:
        tok.normalizer = normalizers.Sequence([normalizers.Lowercase(), normalizers.Replace("\n", f" {NEWLINE} ")])
        tok.pre_tokenizer = pre_tokenizers.Whitespace()
        return tok

    @classmethod
    def from_texts(cls, texts: list[str], n_action_bins: int = 256, vocab_size: int | None = None, multiple_of: int = 64) -> WordTokenizer:
        """Vocabulary = specials + every word in `texts`; vocab_size defaults to the smallest multiple of
        `multiple_of` that holds the words and the action bins."""
        probe = cls._pipeline(Tokenizer(models.WordLevel({"<unk>": 0}, unk_token="<unk>")))
        words: list[str] = []
        seen = set(SPECIALS)
        for text in texts:
            for w, _ in probe.pre_tokenizer.pre_tokenize_str(probe.normalizer.normalize_str(text)):
                if w not in seen:
                    seen.add(w)
                    words.append(w)
        vocab = {w: i for i, w in enumerate(SPECIALS + words)}
        need = len(vocab) + n_action_bins
        if vocab_size is None:
            vocab_size = -(-need // multiple_of) * multiple_of
        tok = cls._pipeline(Tokenizer(models.WordLevel(vocab, unk_token="<unk>")))
        return cls(tok, vocab_size, n_action_bins)

    def encode(self, text: str) -> list[int]:
        return self._tok.encode(text, add_special_tokens=False).ids

    def save(self, folder: str | Path) -> None:
        folder = Path(folder)
        with atomic_path(folder / FILE) as tmp:
            self._tok.save(str(tmp))
        write_json(folder / "tokenizer_meta.json", {"vocab_size": self.vocab_size, "n_action_bins": self.n_action_bins})

    @classmethod
    def load(cls, folder: str | Path) -> WordTokenizer:
        folder = Path(folder)
        meta = read_json(folder / "tokenizer_meta.json")
        return cls(Tokenizer.from_file(str(folder / FILE)), meta["vocab_size"], meta["n_action_bins"])
