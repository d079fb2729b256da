"""Faults in model files (relattr_viz/attributes/model_file.py): truncated, edited, wrong-shaped,
pickled and crafted files are a ModelError that runs nothing (the pickle never executes)."""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import re
import shutil
import struct
import time
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import torch

from relattr_viz.attributes.model import load_model
from relattr_viz.attributes.model_file import tensors_digest
from relattr_viz.errors import ModelError
from relattr_viz.mcapio.reader import SessionReader
from tests.conftest import ConvertedSample
from tests.helpers.cli import bounded_cli, cli, run_cli, sole_error, sole_error_line
from tests.helpers.faults import GIST, MakeSession, no_output, non_utf8, osr_folder, snapshot

pytestmark = pytest.mark.faults

# -- model files ---------------------------------------------------------------------------------


class _Evil:
    """Pickles to a call that creates a marker file when unpickled."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, ...]:
        return (Path.write_text, (self.marker, "pwned"))


def _header(data: bytes) -> tuple[dict[str, Any], int]:
    (n,) = struct.unpack("<Q", data[:8])
    return json.loads(data[8 : 8 + n]), 8 + n


def _resave(dest: Path, edit: Callable[[dict[str, torch.Tensor]], None], redigest: bool) -> Path:
    from safetensors.torch import load_file, save_file

    header, _ = _header(GIST.read_bytes())
    meta = dict(header["__metadata__"])
    tensors = load_file(str(GIST))
    edit(tensors)
    if redigest:
        meta["tensors_sha256"] = tensors_digest(tensors)
    save_file(tensors, str(dest), metadata=meta)
    return dest


def _model_case(case: str, tmp_path: Path, marker: Path) -> tuple[Path, str]:
    data = GIST.read_bytes()
    header, start = _header(data)
    p = tmp_path / f"{case}.safetensors"

    def widen(t: dict[str, torch.Tensor]) -> None:
        t["linear.fc.weight"] = torch.zeros((7, 512), dtype=torch.float16)

    if case.startswith("truncated-"):
        frac = float(case.split("-")[1])
        p.write_bytes(data[: int(len(data) * frac)] if frac < 1 else data[:-1])
        return p, "truncated"
    if case == "header-only":
        p.write_bytes(data[:start])
        return p, "corrupt or truncated"
    if case == "wrong-shape-same-metadata":
        return _resave(p, widen, redigest=False), "does not match its recorded sha256"
    if case == "wrong-shape-redigested":
        return _resave(p, widen, redigest=True), "'linear.fc.weight' has shape (7, 512), expected (6, 512)"
    if case == "tensor-bytes-edited":
        off = header["linear.fc.weight"]["data_offsets"][0]
        b = bytearray(data)
        b[start + off + 3] ^= 0x01
        p.write_bytes(bytes(b))
        return p, "does not match its recorded sha256"
    if case == "nan-tensor-redigested":

        def nan(t: dict[str, torch.Tensor]) -> None:
            t["linear.fc.bias"] = torch.full((6,), float("nan"), dtype=torch.float16)

        return _resave(p, nan, redigest=True), "non-finite"
    if case == "pickle-as-safetensors":
        p.write_bytes(pickle.dumps(_Evil(marker)))
        return p, "not a safetensors file"
    if case == "torch-pth-zip":
        p = tmp_path / "evil.pth"
        torch.save({"w": _Evil(marker)}, p)
        assert zipfile.is_zipfile(p)
        return p, "safetensors"
    if case == "torch-zip-renamed":
        torch.save({"w": _Evil(marker)}, p)
        return p, "safetensors"
    if case == "empty-file":
        p.write_bytes(b"")
        return p, "shorter than its 8-byte header"
    if case == "a-folder":
        p.mkdir()
        return p, "cannot read the model file"
    if case == "missing":
        return tmp_path / "nope.safetensors", "cannot read the model file"
    raise AssertionError(case)


MODEL_CASES = ["truncated-0.0", "truncated-0.5", "truncated-0.9", "truncated-1", "header-only",
               "wrong-shape-same-metadata", "wrong-shape-redigested", "tensor-bytes-edited",
               "nan-tensor-redigested", "pickle-as-safetensors", "torch-pth-zip", "torch-zip-renamed",
               "empty-file", "a-folder", "missing"]  # fmt: skip


@pytest.mark.parametrize("case", MODEL_CASES)
def test_bad_model_file_is_a_model_error_and_runs_nothing(tmp_path: Path, case: str) -> None:
    marker = tmp_path / "MARKER"
    p, needle = _model_case(case, tmp_path, marker)
    before = snapshot(p) if p.is_file() else {}
    with pytest.raises(ModelError, match=needle.replace("(", r"\(").replace(")", r"\)")) as ei:
        load_model(p)
    assert str(p) in str(ei.value)
    assert not marker.exists()
    if before:
        assert snapshot(p) == before


@pytest.mark.parametrize("case", ["pickle-as-safetensors", "torch-pth-zip", "wrong-shape-redigested"])
def test_bad_model_via_cli_convert_and_localize(
    make_session: MakeSession, converted_sample: ConvertedSample, tmp_path: Path, case: str
) -> None:
    marker = tmp_path / "MARKER"
    p, _ = _model_case(case, tmp_path, marker)
    sess = make_session(n_frames=2)
    out = tmp_path / "x.mcap"
    r = cli("convert", sess.root, "-s", sess.date, "-o", out, "--workers", 1, "--model", p)
    sole_error_line(r, str(p))
    no_output(out)
    res = tmp_path / "r.json"
    r = cli("localize", converted_sample.database, converted_sample.queries, "--trials", 1,
            "--model", p, "--out", res)  # fmt: skip
    sole_error_line(r, str(p))
    assert not res.exists()
    assert not marker.exists()


def test_non_utf8_model_path(make_session: MakeSession, tmp_path: Path) -> None:
    """The model's file name goes into the descriptor channel's metadata (UTF-8 only)."""
    sess = make_session(n_frames=3, extra=False)
    model = tmp_path / (non_utf8("gist") + ".safetensors")
    shutil.copy(GIST, model)
    out = tmp_path / "d.mcap"
    r = cli("convert", sess.root, "-s", sess.date, "-o", out, "--workers", 1, "--scale", 1, "--model", model)
    assert r.exit_code == 0, r.output
    with SessionReader(out) as reader:
        info = reader.descriptor_info()
    assert info is not None and info.model_sha256 == hashlib.sha256(GIST.read_bytes()).hexdigest()


# -- 8. crafted files ------------------------------------------------------------------------------


def _crafted_model(dest: Path, **meta_changes: str) -> Path:
    """The shipped gist model with some metadata values replaced (tensors and digest untouched)."""
    from safetensors.torch import load_file, save_file

    header, _ = _header(GIST.read_bytes())
    meta = {**header["__metadata__"], **meta_changes}
    save_file(load_file(str(GIST)), str(dest), metadata=meta)
    return dest


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"linear_hidden": "100000000000"}, "'linear_hidden' = 100000000000 is outside 0..65536"),
        ({"context_config": json.dumps({"hidden": 128, "layers": 10**9, "heads": 4})}, "layers"),
        ({"context_config": json.dumps({"hidden": 128, "layers": 2, "heads": 0})}, "heads"),
        ({"context_config": json.dumps({"hidden": 60000, "layers": 2, "heads": 4})}, "do not fit"),
        ({"attribute_names": json.dumps([f"a{i}" for i in range(100_000)])}, "more than the 64 allowed"),
    ],
)
def test_crafted_model_metadata_is_refused_before_allocating(
    tmp_path: Path, change: dict[str, str], needle: str
) -> None:
    """issue 14 #9 (linear_hidden = 1e11: a torch allocation traceback) and mine (context sizes, names)."""
    import resource

    p = _crafted_model(tmp_path / "crafted.safetensors", **change)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.monotonic()
    with pytest.raises(ModelError, match=needle) as ei:
        load_model(p, device="cpu")
    assert str(p) in str(ei.value)
    assert time.monotonic() - t0 < 10
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0 < 200 * 1024  # under 200 MB more


# -- issue 28 #8: the code fits' metadata, outside the tensor digest ---------------------------------


def _with_codes(
    dest: Path, edit: Callable[[dict[str, Any]], None], raw: dict[str, str] | None = None
) -> Path:
    """The shipped gist model whose ``codes`` metadata is edited (``raw``: fields set to JSON text
    as given, e.g. ``1e400``); its tensors and their digest are untouched."""
    header, _ = _header(GIST.read_bytes())
    codes = json.loads(header["__metadata__"]["codes"])
    edit(codes)
    text = json.dumps({**codes, **dict.fromkeys(raw or {}, "@RAW@")})
    for value in (raw or {}).values():
        text = text.replace('"@RAW@"', value, 1)
    return _crafted_model(dest, codes=text)


_CODES_CASES = {  # case: (raw JSON of a field, what the message names)
    "pca_rank-abc": ({"pca_rank": '"abc"'}, "field 'pca_rank' must be an integer in 0..216, got '\"abc\"'"),
    "seed-list": ({"seed": "[1]"}, "field 'seed' must be an integer in 0..9223372036854775807, got '[1]'"),
    "train_images-1e400": ({"train_images": "1e400"}, "field 'train_images' must be an integer in"),
}


@pytest.mark.parametrize("command", ["localize", "fit-codes"])
@pytest.mark.parametrize("case", sorted(_CODES_CASES))
def test_code_fit_metadata_of_the_wrong_type_is_one_line(
    converted_sample: ConvertedSample, tmp_path: Path, case: str, command: str
) -> None:
    """issue 28 #8: ``pca_rank: "abc"``, ``seed: [1]`` or ``train_images: 1e400`` gave a traceback."""
    raw, needle = _CODES_CASES[case]
    model = _with_codes(tmp_path / "crafted.safetensors", lambda _c: None, raw)
    out = tmp_path / ("r.json" if command == "localize" else "out.safetensors")
    if command == "localize":
        args: list[object] = [converted_sample.database, converted_sample.queries, "--trials", 1]
        r = cli("localize", *args, "--model", model, "-o", out)
    else:
        osr = osr_folder(tmp_path / "osr")
        r = cli(
            "fit-codes", "--model", model, "--osr", osr, "-o", out, "--train-per-category", 2, "--bytes", 2
        )
    sole_error_line(r, str(model), "metadata 'codes'", needle)
    assert not out.exists() and not out.with_name("out.card.json").exists()


@pytest.mark.parametrize(
    ("raw", "edit", "needle"),
    [
        (
            {"pca_rank": "1e30"},
            None,
            "field 'pca_rank' must be an integer in 0..216, got '1e+30'",
        ),  # issue 28
        (None, lambda c: c["codes"][0].update(bytes=1e400), "has a bad entry"),  # mine: OverflowError
        (None, lambda c: c["codes"][0].update(bytes=True), "has a bad entry"),  # mine: taken as 1 byte
        (None, lambda c: c["codes"][0].update(bytes=3.7), "has a bad entry"),  # mine: taken as 3
        ({"fit": '{"a": 1}'}, None, "field 'fit' must be a string"),  # mine: its repr was shown as the fit
        (None, lambda c: c["codes"].append(c["codes"][0]), "lists the 3-byte pca-sign code twice"),  # mine
    ],
)
def test_every_code_fit_metadata_field_is_typed(
    tmp_path: Path,
    raw: dict[str, str] | None,
    edit: Callable[[dict[str, Any]], None] | None,
    needle: str,
) -> None:
    model = _with_codes(tmp_path / "crafted.safetensors", edit or (lambda _c: None), raw)
    with pytest.raises(ModelError, match=re.escape(needle)) as ei:
        load_model(model, device="cpu")
    assert str(model) in str(ei.value)


@pytest.mark.parametrize(
    ("key", "value", "needle"),
    [
        ("seed", "abc", "metadata 'seed' is not an integer: 'abc'"),  # mine: int() traceback in fit-codes
        ("seed", "１２", "metadata 'seed' is not an integer"),  # mine: full-width digits were read as 12
        ("attribute_names", "{not json", "metadata 'attribute_names' is not JSON"),  # mine: a traceback
    ],
)
def test_fit_codes_checks_the_model_metadata_before_any_work(
    tmp_path: Path, key: str, value: str, needle: str
) -> None:
    model = _crafted_model(tmp_path / "crafted.safetensors", **{key: value})
    out = tmp_path / "out.safetensors"
    osr = osr_folder(tmp_path / "osr")
    r = cli("fit-codes", "--model", model, "--osr", osr, "-o", out, "--train-per-category", 2, "--bytes", 2)
    sole_error_line(r, str(model), needle)
    assert not out.exists() and not out.with_name("out.card.json").exists()


# -- issue 28 #9: fit-codes with a malformed card beside its input -----------------------------------


@pytest.mark.parametrize(
    ("card", "needle"),
    [
        ("[1]", "the model card holds a JSON list, not an object"),  # issue 28 #9
        ("{not json", "the model card is not valid JSON"),  # issue 28 #9
        ("[" * 100_000 + "]" * 100_000, "is nested too deeply"),  # mine: a RecursionError traceback
    ],
)
def test_fit_codes_reads_the_card_before_writing_and_writes_both_or_neither(
    tmp_path: Path, card: str, needle: str
) -> None:
    """issue 28 #9: a traceback once the output model was written without its card; a rerun was then
    refused as "already exists"."""
    model = tmp_path / "m.safetensors"
    shutil.copy(GIST, model)
    (tmp_path / "m.card.json").write_text(card)
    before = snapshot(model, tmp_path / "m.card.json")
    out = tmp_path / "new" / "out.safetensors"
    osr = osr_folder(tmp_path / "osr")
    args: list[object] = ["--model", model, "--osr", osr, "-o", out, "--train-per-category", 2, "--bytes", 2]
    sole_error_line(cli("fit-codes", *args), str(tmp_path / "m.card.json"), needle)
    assert not (tmp_path / "new").exists()  # no model, no card, no folder made for them
    assert snapshot(model, tmp_path / "m.card.json") == before
    (tmp_path / "m.card.json").write_text(json.dumps({"model_file": "m.safetensors"}))
    r = cli("fit-codes", *args)  # the same command, once the card is mended
    assert r.exit_code == 0, r.output
    assert json.loads(out.with_name("out.card.json").read_text())["model_file"] == "out.safetensors"


def test_fit_codes_with_a_fifo_as_the_card_is_refused_without_blocking(tmp_path: Path) -> None:
    """mine: a FIFO beside the model as its card blocked fit-codes for ever (its own process)."""
    model = tmp_path / "m.safetensors"
    shutil.copy(GIST, model)
    os.mkfifo(tmp_path / "m.card.json")
    out = tmp_path / "out.safetensors"
    osr = osr_folder(tmp_path / "osr")
    args = [
        "--model",
        str(model),
        "--osr",
        str(osr),
        "-o",
        str(out),
        "--train-per-category",
        "2",
        "--bytes",
        "2",
    ]
    p = run_cli(["fit-codes", *args], timeout=90)
    sole_error(p, "m.card.json", "cannot read the model card: it is a FIFO, not a regular file")
    assert not out.exists()


# -- model files that are no regular file, or too large to read (mine) --------------------------------


@pytest.mark.parametrize(
    ("kind", "needle"),
    [
        ("fifo", "cannot read the model file: it is a FIFO, not a regular file"),  # blocked for ever
        ("dev-zero", "cannot read the model file: it is a device, not a regular file"),  # read until OOM
        ("sparse-3GiB", "the model file is 3.0 GiB, more than one can be (1.0 GiB); not read"),  # read whole
    ],
)
def test_a_model_file_is_read_only_from_a_bounded_regular_file(
    make_session: MakeSession, tmp_path: Path, kind: str, needle: str
) -> None:
    model = tmp_path / "m.safetensors"
    if kind == "fifo":
        os.mkfifo(model)
    elif kind == "dev-zero":
        model.symlink_to("/dev/zero")
    else:
        with model.open("wb") as fh:
            fh.truncate(3 << 30)
    sess = make_session(n_frames=2)
    out = tmp_path / "x.mcap"
    args = [
        "convert",
        str(sess.root),
        "-s",
        sess.date,
        "-o",
        str(out),
        "--workers",
        "1",
        "--model",
        str(model),
    ]
    sole_error(bounded_cli(args, memory_gib=3, timeout=90), str(model), needle)
    no_output(out)
