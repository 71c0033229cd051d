"""Training samples read from bags, without rclpy: the bag reader, the sample cut, the store, the loader.

- :mod:`.bag`: one bag -> one :class:`~.bag.Episode` (``mcap`` + ``rosbags``; frames kept zstd-compressed).
- :mod:`.sampling`: the episode on the 15 Hz data timeline (:class:`~.sampling.Timeline`), the pairing rule,
  the masks and the skew rejection; :func:`~.sampling.sample_window` reads one sample out of it.
- :mod:`.store`: the dataset directory (manifest with bag hashes, one atomically written directory per episode).
- :mod:`.build`: ``facet0 dataset build`` (incremental); :mod:`.info`: ``facet0 dataset info``.
- :mod:`.loader` (torch): :class:`~.loader.SampleDataset` and :func:`~.loader.make_loader`.
- :mod:`.transforms`: the chunk relative to the current position, the normalizer fitted on the training split.

This package's ``__init__`` imports nothing (torch loads only with :mod:`.loader`); docs/data.md describes it.
"""
