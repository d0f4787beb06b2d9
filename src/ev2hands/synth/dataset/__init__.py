"""Dataset stage: one sequence → events + GT (pipeline), shard writer, manifest, generation, previews."""
