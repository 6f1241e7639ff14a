#!/usr/bin/python3
"""Reference word-piece ids from Hugging Face `tokenizers` (the pinned wheel scripts/fetch_text_encoder.py unpacks
into the cache, or an installed one), for the native tokenizer's tests.

Usage: scripts/wordpiece_reference.py TOKENIZER_JSON IN_JSON OUT_JSON
IN_JSON is {set name: [text, ...]}; OUT_JSON gets {set name: [[id, ...], ...]}, each text as [CLS] ... [SEP] without
truncation. Exits 77 when `tokenizers` cannot be imported (the tests then compare with their committed fixture).
"""
import json
import sys

from fetch_text_encoder import python_dir

if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    sys.path.insert(0, str(python_dir()))
    try:
        import tokenizers
    except ImportError:
        print(f"wordpiece_reference: tokenizers is not installed (nor in {python_dir()})", file=sys.stderr)
        sys.exit(77)
    tokenizer = tokenizers.Tokenizer.from_file(sys.argv[1])
    tokenizer.no_truncation()
    tokenizer.no_padding()
    with open(sys.argv[2], encoding="utf-8") as f:
        sets = json.load(f)
    ids = {name: [e.ids for e in tokenizer.encode_batch(texts, add_special_tokens=True)] for name, texts in sets.items()}
    with open(sys.argv[3], "w", encoding="utf-8") as f:
        json.dump(ids, f)
