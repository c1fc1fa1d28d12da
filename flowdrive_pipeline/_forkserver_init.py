"""Preloaded by the multiprocessing forkserver of `parallel.run_items` (not for import
elsewhere): the forkserver dies with the stage process that started it."""

from flowdrive_pipeline.parent_death import die_with_parent

die_with_parent()
