"""Dataset generation: motion -> body model -> samplers -> exact ground truth -> shards.

``PROTOCOL_VERSION`` is the semver of the sample protocol: any change that alters the
bytes of a generated sample bumps it (the dataset directory is named after it).
"""

PROTOCOL_VERSION = "1.1.0"
GENERATOR_VERSION = "0.2.0"
