"""The harness core every track stands on: where a method runs and what walls it (runner,
worker, channel, sandbox, kernel_cache), calling it and checking what it answers (calls),
timing it (timing, first_sight), what it rests on (trust, provenance), the withheld draws
(fresh_draw) and the records it writes (record_kinds, records, signature). Nothing here imports
a track (``benchmark.evaluate``, ``calibration``, ``gradients``, ``planning``, ``streaming``)."""
