"""Training augmentation, the paper's: brightness/contrast, shift and zoom, Gaussian blur.

This is the only module that imports albumentations.  There is no rotation and no horizontal
flip: a flip would turn a right turn into a left one (and a rotation changes what "straight
ahead" looks like from the walker's fixed camera).

Determinism: the pipeline is reseeded before every sample with ``Compose.set_random_seed`` from
``(seed, epoch, index)`` (mixed by :class:`numpy.random.SeedSequence`).  A sample's augmentation
therefore depends only on those three numbers, not on which DataLoader worker draws it or in
which order: the same seed gives the same epoch whatever ``num_workers`` is.

Photometric augmentation models a change of light in the camera frames, applied as if to the
four frames before they are combined, and never to the centred padding, which is the form's
"no content" value at evaluation and must stay so in training:

* ``add`` (:class:`AddLight`): a contrast change about the content's mean, then a
  multiplicative brightness (a gain, as Keras' ``brightness_range``: a change of exposure
  multiplies each frame and hence their sum), both on the content only; the zero padding stays
  exactly 0.  Until issue 23 this was albumentations' ``RandomBrightnessContrast``, whose
  brightness is *additive* (``x + b``): it lifted the padding (45 % of a cropped 64 px image)
  off 0 in half of the training images.
* ``dif`` (:class:`DifferenceContrast`): a brightness offset cancels in the difference and a
  contrast factor scales it, so only a contrast change about 0.5 (the "no motion" level, also
  the padding, which it leaves at 0.5): shifting that level, as a plain brightness change of the
  DIF image would, tells the network that a still scene moved (observed: a ResNet trained so
  classified every unaugmented stop window as walk in eval mode).

Segmentation (approach 3): :meth:`Augmenter.pair` augments an image and its leg mask together.
The spatial transform (``A.Affine`` shift/zoom) moves both identically (the mask with
nearest-neighbour interpolation and ``fill_mask=0`` = background where the shift uncovers the
border); the photometric ones (brightness/contrast, blur) touch the image only.  Passing a mask
draws no extra random numbers: for the same (seed, epoch, index) the image of :meth:`pair` is
exactly the image of :meth:`__call__`.
"""

from __future__ import annotations

from dataclasses import dataclass

import albumentations as A
import cv2
import numpy as np

from walkintent.data.inputs import pad_value


@dataclass(frozen=True)
class AugmentConfig:
    """Ranges of the random transforms (each applied with its own probability)."""

    brightness: float = 0.2  # add: gain in 1 ± this (multiplicative, as Keras' brightness_range)
    contrast: float = 0.2  # ± fraction
    p_brightness_contrast: float = 0.5
    shift: float = 0.1  # ± fraction of the width/height
    zoom: float = 0.1  # scale in [1 − zoom, 1 + zoom]
    p_affine: float = 0.5
    blur_sigma: tuple[float, float] = (0.1, 1.5)
    p_blur: float = 0.3


def sample_seed(seed: int, epoch: int, index: int) -> int:
    """A 32-bit seed that depends only on (seed, epoch, index)."""
    state = np.random.SeedSequence([seed % 2**32, max(epoch, 0), max(index, 0)])
    return int(state.generate_state(1)[0])


class DifferenceContrast(A.ImageOnlyTransform):
    """Scale a DIF image about its "no change" level 0.5 by a random factor in 1 ± limit.

    Equivalent to a contrast change of the four frames before their difference; a brightness
    change of the frames has no effect on a difference, so none is applied.
    """

    class InitSchema(A.ImageOnlyTransform.InitSchema):
        limit: float

    def __init__(self, limit: float = 0.2, p: float = 0.5) -> None:
        super().__init__(p=p)
        self.limit = limit

    def get_params(self) -> dict[str, float]:
        return {"alpha": self.py_random.uniform(1.0 - self.limit, 1.0 + self.limit)}

    def apply(self, img: np.ndarray, alpha: float = 1.0, **params: object) -> np.ndarray:
        return ((img - 0.5) * alpha + 0.5).astype(img.dtype, copy=False)

    def get_transform_init_args_names(self) -> tuple[str, ...]:
        return ("limit",)


def content_box(image: np.ndarray, fill: float) -> tuple[slice, slice]:
    """The rows and columns of ``image`` [H, W, C] inside its centred padding.

    The padding is what :func:`walkintent.data.inputs.resize_pad` writes: whole border rows or
    columns equal to ``fill``.  A content row that is entirely ``fill`` at the border is counted
    as padding, which changes nothing for a gain (0 stays 0).
    """
    content = np.any(image != fill, axis=-1)
    rows, cols = np.flatnonzero(content.any(axis=1)), np.flatnonzero(content.any(axis=0))
    if rows.size == 0:
        return slice(0, 0), slice(0, 0)
    return slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1)


class AddLight(A.ImageOnlyTransform):
    """A change of light of the four frames, on an ADD image: contrast about the content's mean
    by a factor in 1 ± ``contrast``, then a gain in 1 ± ``brightness``; the padding stays 0.

    The gain is Keras' ``brightness_range`` (multiplicative); albumentations' brightness is
    additive, which would move the padding and every black pixel.
    """

    class InitSchema(A.ImageOnlyTransform.InitSchema):
        brightness: float
        contrast: float

    def __init__(self, brightness: float = 0.2, contrast: float = 0.2, p: float = 0.5) -> None:
        super().__init__(p=p)
        self.brightness = brightness
        self.contrast = contrast

    def get_params(self) -> dict[str, float]:
        return {
            "alpha": self.py_random.uniform(1.0 - self.contrast, 1.0 + self.contrast),
            "gain": self.py_random.uniform(1.0 - self.brightness, 1.0 + self.brightness),
        }

    def apply(
        self, img: np.ndarray, alpha: float = 1.0, gain: float = 1.0, **params: object
    ) -> np.ndarray:
        rows, cols = content_box(img, 0.0)
        out = img.copy()
        content = out[rows, cols]
        if content.size:
            mean = content.mean(axis=(0, 1), keepdims=True)
            out[rows, cols] = np.clip(((content - mean) * alpha + mean) * gain, 0.0, 1.0)
        return out

    def get_transform_init_args_names(self) -> tuple[str, ...]:
        return ("brightness", "contrast")


class Augmenter:
    """Callable ``(image float32 HWC [0,1], epoch, index) -> augmented image``; :meth:`pair`
    augments an image and its mask together."""

    def __init__(self, form: str, seed: int = 0, config: AugmentConfig | None = None) -> None:
        self.form = form
        self.seed = seed
        self.config = config or AugmentConfig()
        c = self.config
        fill = pad_value(form)
        photometric = (
            [DifferenceContrast(c.contrast, p=c.p_brightness_contrast)]
            if form == "dif"
            else [AddLight(c.brightness, c.contrast, p=c.p_brightness_contrast)]
        )
        self.compose = A.Compose(
            [
                *photometric,
                A.Affine(
                    translate_percent={"x": (-c.shift, c.shift), "y": (-c.shift, c.shift)},
                    scale=(1.0 - c.zoom, 1.0 + c.zoom),
                    rotate=0.0,
                    shear=0.0,
                    fill=fill,
                    fill_mask=0,
                    mask_interpolation=cv2.INTER_NEAREST,
                    p=c.p_affine,
                ),
                A.GaussianBlur(blur_limit=(3, 5), sigma_limit=c.blur_sigma, p=c.p_blur),
            ],
            strict=True,
            seed=seed,
        )

    def __call__(self, image: np.ndarray, epoch: int, index: int) -> np.ndarray:
        self.compose.set_random_seed(sample_seed(self.seed, epoch, index))
        out = self.compose(image=image)["image"]
        return np.clip(out, 0.0, 1.0, out=out) if out.dtype == np.float32 else out

    def pair(
        self, image: np.ndarray, mask: np.ndarray, epoch: int, index: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """Augment an image (float32 HWC) and its mask (``[H, W]`` in {0, 1}) together.

        Returns the augmented image (as :meth:`__call__`) and the mask as float32 ``[H, W]`` in
        {0, 1}, moved by the same shift/zoom as the image.
        """
        if mask.shape != image.shape[:2]:
            raise ValueError(f"mask shape {mask.shape} does not match image {image.shape[:2]}")
        self.compose.set_random_seed(sample_seed(self.seed, epoch, index))
        result = self.compose(image=image, mask=(mask > 0).astype(np.uint8))
        out = result["image"]
        if out.dtype == np.float32:
            np.clip(out, 0.0, 1.0, out=out)
        return out, (result["mask"] > 0).astype(np.float32)


def build_augmenter(form: str, seed: int = 0, config: AugmentConfig | None = None) -> Augmenter:
    """The paper's training augmentation for an input form (fill follows the form)."""
    return Augmenter(form, seed, config)
