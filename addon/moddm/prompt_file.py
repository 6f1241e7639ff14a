"""Prompt files of the batch jobs (batch.py in Blender, scripts/dask_batch.py over Dask); no Blender here.

prompts.txt: one prompt per line (blank lines and lines starting with # are ignored).
prompts.csv: columns prompt[,seconds[,seed[,name]]], an optional header row naming them. A duration of "auto" takes
each clause's length from the text (a model that reads sentences)."""
import csv
import os
import re

from .native import ModdmError


def read_prompts(path, seconds, seed):
    """[(line, name, prompt, seconds, seed)]; values that do not parse are kept so the job reports them."""
    if not os.path.isfile(path):
        raise ModdmError(f"no prompt file at '{path}'")
    with open(path, newline="", encoding="utf-8") as f:
        if path.lower().endswith(".csv"):
            rows = list(csv.reader(f))
            if rows and rows[0] and rows[0][0].strip().lower() == "prompt":
                rows = [(i + 2, r) for i, r in enumerate(rows[1:])]
            else:
                rows = [(i + 1, r) for i, r in enumerate(rows)]
        else:
            rows = [(i + 1, [line.rstrip("\n")]) for i, line in enumerate(f)
                    if line.strip() and not line.lstrip().startswith("#")]
    jobs = []
    for line, row in rows:
        if not row:
            continue
        cells = [c.strip() for c in row] + [""] * 4
        jobs.append((line, cells[3], cells[0], cells[1] or seconds, cells[2] or seed))
    return jobs


def lengths_from_text(seconds):
    """Whether a job's duration (a cell or the --seconds flag, as read) asks for the lengths from the text."""
    return str(seconds).strip() == "auto"


def file_name(index, name, prompt):
    """The output file's stem: the 1-based index, then the row's name or the prompt as letters and digits."""
    stem = re.sub(r"[^A-Za-z0-9]+", "_", name or prompt).strip("_")[:48] or "motion"
    return f"{index:03d}_{stem}"
