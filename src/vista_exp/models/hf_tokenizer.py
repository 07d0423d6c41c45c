"""A released checkpoint's own tokenizer (Llama-2's, with OpenVLA's <PAD>) behind the sample code's interface.

Ids as OpenVLA uses them: vocab_size is the base vocabulary (32000; the added <PAD> = 32000 and the
embedding rows padded up to a multiple of 64 are not part of it), so the action bins are the ids
vocab_size - 256 .. vocab_size - 1 = 31744..31999. The image placeholders that Llava replaces with patch
features use the first padded embedding row (32001), which no text ever produces.

A prompt that ends in a space ("...\\nOut: ") is encoded as the text without it plus the "▁" token
(29871 in Llama's vocabulary), which is what OpenVLA's training text puts before the action tokens and
what its inference appends when the prompt lacks it.
"""

from __future__ import annotations

import os
from pathlib import Path

from vista_exp.errors import VistaError
from vista_exp.fileio import read_json, write_json

META = "vista_tokenizer.json"
SPACE = "▁"


class HFTokenizer:
    def __init__(self, tokenizer, vocab_size: int, n_action_bins: int = 256, embedding_rows: int | None = None):
        self._tok = tokenizer
        self.vocab_size, self.n_action_bins = int(vocab_size), int(n_action_bins)
        self.bos_id, self.eos_id = tokenizer.bos_token_id, tokenizer.eos_token_id
        self.pad_id = tokenizer.pad_token_id if tokenizer.pad_token_id is not None else self.eos_id
        self.unk_id = tokenizer.unk_token_id
        self.image_id = len(tokenizer)  # the first embedding row past every real token
        if embedding_rows is not None and self.image_id >= embedding_rows:
            raise VistaError(
                f"the tokenizer has {len(tokenizer)} tokens but the model's embedding only {embedding_rows} rows",
                "use the tokenizer files of the same snapshot as the weights",
            )
        self.space_id = tokenizer.convert_tokens_to_ids(SPACE)
        if self.space_id in (None, self.unk_id):
            raise VistaError(f"the tokenizer has no {SPACE!r} token", "use the snapshot's Llama tokenizer")

    @classmethod
    def from_folder(cls, path: str | os.PathLike, n_action_bins: int = 256, embedding_rows: int | None = None) -> HFTokenizer:
        from transformers import AutoTokenizer, LlamaConfig

        path = Path(path)
        if not any((path / f).exists() for f in ("tokenizer.json", "tokenizer.model")):
            raise VistaError(
                f"'{path}' has no tokenizer (tokenizer.json or tokenizer.model)",
                "download the snapshot's tokenizer files into the same folder",
            )
        # config: the snapshot's config.json is OpenVLA's, which transformers does not know; its LM is Llama
        tok = AutoTokenizer.from_pretrained(str(path), local_files_only=True, config=LlamaConfig())
        meta = read_json(path / META) if (path / META).exists() else {}
        # Llama's base vocabulary: what the tokenizer holds before the tokens added on top (OpenVLA's <PAD>)
        return cls(tok, meta.get("vocab_size", tok.vocab_size), meta.get("n_action_bins", n_action_bins), embedding_rows)

    def __len__(self) -> int:
        return len(self._tok)

    def encode(self, text: str) -> list[int]:
        if text.endswith(" "):
            return self._tok(text.rstrip(" "), add_special_tokens=False).input_ids + [self.space_id]
        return self._tok(text, add_special_tokens=False).input_ids

    def save(self, folder: str | os.PathLike) -> None:
        self._tok.save_pretrained(str(folder))
        write_json(Path(folder) / META, {"vocab_size": self.vocab_size, "n_action_bins": self.n_action_bins})

    save_pretrained = save

    @classmethod
    def load(cls, folder: str | os.PathLike) -> HFTokenizer:
        return cls.from_folder(folder)


def llama_style_word_tokenizer(texts: list[str], n_action_bins: int = 256):
    """A transformers tokenizer with Llama's conventions over the pieces of `texts` (for a snapshot of our own:
    vista_exp.models.released): metaspace pieces ("▁what", punctuation apart), <unk> <s> </s> and "▁" first, the
    pieces in sorted order, then `n_action_bins` reserved tokens that no text produces (the ids the action bins
    take, the last of the base vocabulary as in Llama's), and <PAD> added on top as OpenVLA's. The same texts give
    the same ids on every machine; a piece it never saw encodes as <unk>."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    pre = pre_tokenizers.Sequence(
        [pre_tokenizers.Metaspace(replacement=SPACE, prepend_scheme="first"), pre_tokenizers.Punctuation("isolated")]
    )
    pieces = sorted({piece for text in texts for piece, _ in pre.pre_tokenize_str(text)} - {SPACE})
    specials = ["<unk>", "<s>", "</s>", SPACE]
    reserved = [f"<action_{i}>" for i in range(n_action_bins)]  # "<", "action", ... pieces never make one
    vocab = {token: i for i, token in enumerate(specials + pieces + reserved)}
    tok = Tokenizer(models.WordLevel(vocab, unk_token="<unk>"))
    tok.pre_tokenizer = pre
    tok.decoder = decoders.Metaspace(replacement=SPACE, prepend_scheme="first")
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, bos_token="<s>", eos_token="</s>", unk_token="<unk>")
    fast.add_special_tokens({"pad_token": "<PAD>"})
    return fast
