"""Episodes on disk, action chunks, prompts, samples and DataModules."""
