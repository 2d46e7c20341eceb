"""Weight digests: the values existing caches hashed into their configs stay the same.

The expected hex strings were computed by the code this module replaced
(``file_digest`` / ``state_digest`` of ``sgcli.fewshot.vit`` and
``file_sha256`` / ``state_dict_sha256`` of ``sgcli.segment.sam``); a change
here would make every cache made with those weights stale.
"""

from __future__ import annotations

import hashlib
import os

import torch

from sgcli.store.digest import checkpoint_digest, file_sha256, state_sha256


def test_checkpoint_digest_keeps_the_keys_and_digits(tmp_path):
    path = tmp_path / "w.pth"
    path.write_bytes(b"weights" * 100)
    assert checkpoint_digest(path, 16) == {  # the ViT embedders'
        "checkpoint": "w.pth",
        "checkpoint_bytes": 700,
        "checkpoint_sha256": "a82087423a13cb9d",
    }
    assert list(checkpoint_digest(path, 12)) == [
        "checkpoint",
        "checkpoint_bytes",
        "checkpoint_sha256",
    ]
    assert checkpoint_digest(path, 12)["checkpoint_sha256"] == "a82087423a13"  # SAM's
    assert file_sha256(path) == hashlib.sha256(b"weights" * 100).hexdigest()


def test_a_rewritten_file_is_hashed_again(tmp_path):
    path = tmp_path / "w.pth"
    path.write_bytes(b"a" * 10)
    first = file_sha256(path)
    path.write_bytes(b"b" * 11)
    os.utime(path, ns=(1, 1))
    assert file_sha256(path) != first == hashlib.sha256(b"a" * 10).hexdigest()


def test_state_digests_of_both_schemes():
    vit_state = {
        "b.weight": torch.arange(6, dtype=torch.float32).reshape(2, 3) / 7,
        "a.bias": torch.tensor([0.5, -1.25], dtype=torch.float16),
        "n": torch.tensor(3),
    }
    assert state_sha256(vit_state, typed=False)[:16] == "8d6e5d72912217e5"
    linear = torch.nn.Linear(3, 2)
    with torch.no_grad():
        linear.weight.copy_(torch.arange(6.0).reshape(2, 3) / 7)
        linear.bias.copy_(torch.tensor([0.5, -1.25]))
    sam_state = {f"lin.{k}": v for k, v in linear.state_dict().items()} | {"n": torch.tensor(3)}
    assert state_sha256(sam_state, typed=True) == (
        "f9c3e9d6612a5334a065c7386ae8503dc702f17b0b359d5f151349f1848452f7"
    )
    # the untyped scheme hashes values, so an fp16 copy of fp16-exact values agrees; the typed one not
    exact = {"w": torch.arange(6, dtype=torch.float32) / 8, "n": torch.tensor(3)}
    half = {"w": exact["w"].half(), "n": exact["n"]}
    assert state_sha256(half, typed=False) == state_sha256(exact, typed=False)
    assert state_sha256(half, typed=True) != state_sha256(exact, typed=True)
