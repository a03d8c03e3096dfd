"""`icrl.data` as a PyTorch `IterableDataset`.

    loader = torch.utils.data.DataLoader(IcrlSequences("trainer/configs/tiny.toml", seed=0), batch_size=None)
    for batch in loader:          # dict of tensors: images, steps, targets, mask, dynamics (float32), task_ids (uint64)
        ...

Each item is already a whole batch of the config's `data.batch_size`
sequences, so the loader takes `batch_size=None`. With `num_workers=0` (the
default) the batches are byte for byte those `icrl-train` trains on for that
seed. With W workers, worker `w` draws the stream of seed `seed + w`, so the
workers never repeat each other's sequences, and the loader interleaves
them: the same data distribution, not the same bytes.
"""

import torch

import icrl


class IcrlSequences(torch.utils.data.IterableDataset):
    """An endless stream of training batches (`icrl.data.sequences`) as tensors."""

    def __init__(self, data=None, seed=0):
        super().__init__()
        self.data, self.seed = data, seed

    def __iter__(self):
        info = torch.utils.data.get_worker_info()
        seed = self.seed + (info.id if info is not None else 0)
        for batch in icrl.data.sequences(self.data, seed):
            # The arrays view bytes owned by the batch; from_numpy keeps them
            # alive without a copy.
            yield {k: torch.from_numpy(v) for k, v in batch.items()}
