"""One default and one minimum for the network's input side, checked by every layer alike."""

from __future__ import annotations

import pytest
import torch

from walkintent.config import resolve
from walkintent.errors import ConfigError
from walkintent.export import PreprocessingContract
from walkintent.image_size import DEFAULT_IMAGE_SIZE, MIN_IMAGE_SIZE
from walkintent.models import get_model, list_models

#: Networks that take no image of their own: a kinematic stream, or the clips of approach 4
#: around a window backbone (which is one of the others).
NOT_IMAGE_NETS = {"kinematic_decoder", "temporal_decoder"}
#: VGG-16's five 2x poolings need twice the minimum; torch refuses a smaller input.
NEEDS_MORE = {"vgg16_bn": 2 * MIN_IMAGE_SIZE}


def runs_at(name: str, size: int) -> bool:
    net = get_model(name, num_classes=4, weights="none").eval()
    try:
        with torch.no_grad():
            net(torch.rand(1, 3, size, size))
    except (RuntimeError, ValueError):  # torch's, or the UNET's own size check
        return False
    return True


@pytest.mark.parametrize("name", sorted(set(list_models()) - NOT_IMAGE_NETS))
def test_every_network_runs_at_its_minimum(name: str) -> None:
    assert runs_at(name, NEEDS_MORE.get(name, MIN_IMAGE_SIZE))


def test_the_minimum_is_the_unets() -> None:
    """Not an arbitrary figure: approach 3's UNET does not run at half of it."""
    assert runs_at("unet", MIN_IMAGE_SIZE) and not runs_at("unet", MIN_IMAGE_SIZE // 2)
    assert not runs_at("vgg16_bn", MIN_IMAGE_SIZE)


def test_the_config_the_datamodule_and_the_contract_check_the_same_minimum() -> None:
    from walkintent.data.datamodule import WalkIntentDataModule

    too_small = MIN_IMAGE_SIZE - 1
    assert resolve([])["data"]["image_size"] == DEFAULT_IMAGE_SIZE
    assert PreprocessingContract().image_size == DEFAULT_IMAGE_SIZE
    assert resolve([], {"data.image_size": MIN_IMAGE_SIZE})["data"]["image_size"] == MIN_IMAGE_SIZE
    assert PreprocessingContract(image_size=MIN_IMAGE_SIZE).image_size == MIN_IMAGE_SIZE
    message = f"must be an integer >= {MIN_IMAGE_SIZE}, got {too_small}"
    with pytest.raises(ConfigError, match=f"data.image_size {message}"):
        resolve([], {"data.image_size": too_small})
    with pytest.raises(ConfigError, match=f"contract image_size {message}"):
        PreprocessingContract(image_size=too_small)
    with pytest.raises(ConfigError, match=f"image_size {message}"):
        WalkIntentDataModule(data_dir="no-such-dataset", image_size=too_small)
