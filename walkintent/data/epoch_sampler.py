"""The epoch protocol of the training samplers: items are asked for as ``(epoch, index)``, so
that a persistent worker knows the epoch it draws an augmentation for."""

from __future__ import annotations

from collections.abc import Iterable, Iterator

from torch.utils.data import Sampler


class EpochSampler(Sampler[tuple[int, int]]):
    """Yields ``(epoch, index)`` for each index of :meth:`_order` (the epoch's draw).

    Lightning calls :meth:`set_epoch` before each epoch; used on its own, each new iteration
    moves to the next epoch.
    """

    def __init__(self) -> None:
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def _order(self, epoch: int) -> Iterable[int]:
        """The indices of epoch ``epoch``, in the order they are drawn."""
        raise NotImplementedError

    def __iter__(self) -> Iterator[tuple[int, int]]:
        epoch = self.epoch
        self.epoch += 1
        for i in self._order(epoch):
            yield epoch, i
