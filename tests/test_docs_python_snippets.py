"""Every ```python block of README.md, data/README.md, acquisition/README.md and ARCHITECTURE.md runs as
written (the shell blocks are `test_documented_commands.py`'s), with stand-ins for what a user has at hand.

- The blocks of one document run in order in one namespace, in a temporary folder (what they write lands
  there), as a reader who pastes them one after the other would run them.
- The names the prose leaves to the reader (`left`, `right`, `next_left`, `next_right`, `rgb_left`,
  `rgb_right`, `nir_left`, `nir_right`, `rgb`, `nir`) are tiny (H, W, 3) uint8 views of a shifted random
  texture (NIR (H, W)); the blocks' `480` x `640` (the export size) become that H x W.
- The released weights are stood in for by the committed demo weights (`STAND_INS`: each quoted file name is
  replaced by the demo file's path); a quoted `.pth` without a stand-in fails the test, so a new snippet
  names its stand-in here.
- A block that imports an optional extra (onnxruntime, jax2onnx through `export.to_onnx`) is skipped only when
  that extra is not installed, as `test_export.py` does.
"""

from __future__ import annotations

import importlib.util
import re
import warnings

import numpy as np
import pytest

from train_helpers import REPO

DOCS = ["README.md", "data/README.md", "acquisition/README.md", "ARCHITECTURE.md"]
DEMO = REPO / "checkpoints" / "demo"
STAND_INS = {  # a released file a snippet names -> the committed demo weights that stand in for it
    "raftstereo-middlebury.pth": DEMO / "raft_stereo.npz",
    "raftstereo-realtime.pth": DEMO / "raft_stereo.npz",
    "raftstereo-eth3d.pth": DEMO / "raft_stereo.npz",
    "raftstereo-sceneflow.pth": DEMO / "raft_stereo.npz",
    "model_feature_fusion.pth": DEMO / "feature_fusion.npz",
    "model_image_fusion.pth": DEMO / "image_fusion.npz",
}
H, W = 40, 72  # padded to 64 x 96 inside the programs
EXTRAS = {"onnxruntime": "onnxruntime", "to_onnx": "jax2onnx"}  # a name in a block -> the module it needs


def python_blocks(doc: str) -> list[tuple[int, str]]:
    """(first line number, source) of every ```python / ```py block of `doc`."""
    blocks, current, start = [], None, 0
    for number, line in enumerate((REPO / doc).read_text().splitlines(), 1):
        stripped = line.strip()
        if current is None and re.fullmatch(r"```(python|py)\s*", stripped):
            current, start = [], number + 1
        elif current is not None and stripped.startswith("```"):
            blocks.append((start, "\n".join(current) + "\n"))
            current = None
        elif current is not None:
            current.append(line)
    assert current is None, f"{doc}: a ```python block opened at line {start - 1} is never closed"
    return blocks


BLOCKS = [(doc, line, source) for doc in DOCS for line, source in python_blocks(doc)]


def prepared(source: str) -> str:
    """The block with the stand-ins' paths and the tiny size."""
    for released, stand_in in STAND_INS.items():
        source = source.replace(f'"{released}"', repr(str(stand_in)))
    unknown = re.findall(r"[\"']([^\"']+\.pth)[\"']", source)
    assert not unknown, f"no stand-in for {unknown}: add one to STAND_INS"
    return re.sub(r"\b640\b", str(W), re.sub(r"\b480\b", str(H), source))


def reader_inputs() -> dict:
    rng = np.random.default_rng(0)
    texture = rng.integers(0, 256, (H, W + 4, 3), dtype=np.uint8)
    left, right = texture[:, 4:], texture[:, :W]
    return {"left": left, "right": right, "next_left": np.roll(left, 1, axis=1),
            "next_right": np.roll(right, 1, axis=1), "rgb_left": left, "rgb_right": right,
            "nir_left": left[..., 1], "nir_right": right[..., 1], "rgb": left, "nir": left[..., 1]}


@pytest.fixture(scope="module")
def namespaces():
    """One namespace per document, shared by its blocks in order (filled by the test of each block)."""
    return {}


def test_the_docs_have_python_blocks_and_every_stand_in_is_used():
    assert len([b for b in BLOCKS if b[0] == "README.md"]) >= 3, BLOCKS
    text = "".join(source for _, _, source in BLOCKS)
    assert all(f'"{name}"' in text for name in STAND_INS), [n for n in STAND_INS if f'"{n}"' not in text]
    assert all(path.is_file() for path in STAND_INS.values())


@pytest.mark.parametrize("doc, line, source", BLOCKS, ids=[f"{d}:{n}" for d, n, _ in BLOCKS])
def test_python_block_runs(doc, line, source, namespaces, tmp_path_factory, monkeypatch):
    for name, module in EXTRAS.items():
        if re.search(rf"\b{name}\b", source) and importlib.util.find_spec(module) is None:
            pytest.skip(f"{doc}:{line} needs {module} (the [export] extra)")
    if doc not in namespaces:
        namespaces[doc] = {"__name__": "__snippet__", "folder": tmp_path_factory.mktemp("snippets"),
                           **reader_inputs()}
    namespace = namespaces[doc]
    monkeypatch.chdir(namespace["folder"])
    code = compile(prepared(source), f"{doc}:{line}", "exec")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a snippet that warns (random weights, deprecations) is a finding
        warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"(?!rgbnir_jax)")
        exec(code, namespace)  # noqa: S102 -- the documentation's own code
    _check_results(doc, source, namespace)


def _check_results(doc: str, source: str, ns: dict) -> None:
    """What each README block computes has the shapes its comments give."""
    if doc != "README.md":
        return
    if "make_disparity_fn" in source:  # the inference API block
        model = ns["model"]
        assert ns["every"].shape == (32, 1, H, W) and ns["next_disparity"].shape == (1, H, W)
        np.testing.assert_allclose(ns["disparity"], model.disparity(ns["left"], ns["right"], iters=32),
                                   atol=1e-4)  # the pure function computes what the model does
        assert ns["bf16"].compute_dtype == "bfloat16"
    if "load_feature_fusion_model" in source:
        assert ns["disparity"].shape == (1, H, W) and ns["fused"].shape == (1, H, W, 3)
        assert callable(ns["classical"].hsv_fusion)
    if "export.to_onnx" in source:
        expected = np.asarray(ns["model"].disparity(ns["left"], ns["right"], iters=7))
        assert ns["disparity"].shape == (1, H, W)
        assert np.abs(ns["disparity"] - expected).max() < 1e-3  # ONNX as the jitted model (README's bound)
        assert np.abs(np.asarray(ns["fn"](ns["left"], ns["right"])) - expected).max() < 1e-3
