# Train on the dataset folder data.root=DIR as it is: `data.generator=from_manifest` (or, as
# this group's option, `generator@data.generator=from_manifest`). The folder must exist; name
# it explicitly, since the default root is named after the generator's seed. The run takes
# the generator config that the folder's manifest.json records, and the run's config.yaml
# records that config, not this file. Without this option, a folder made with another
# generator config is refused, naming the differing keys (docs/data.md).
from_manifest: true   # the only key: a marker (ustar.data.episodes.is_from_manifest)
