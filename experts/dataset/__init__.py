"""The expert dataset: per-episode shards (`shard`), the collector (`collect`, console `dos-collect`), the index
and statistics (`index`, `stats`), and the clip dataset for training (`torch_dataset`, imported lazily so the
collector needs no torch)."""
from experts.dataset.index import read_index, reconcile
from experts.dataset.recorder import EpisodeRecorder
from experts.dataset.shard import Shard, ShardError, write_shard

__all__ = ["EpisodeRecorder", "Shard", "ShardError", "read_index", "reconcile", "write_shard"]
