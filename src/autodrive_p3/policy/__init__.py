"""The driving policy: the VLM folder (tiny or a local Qwen2.5-VL), generation backends, the answer parser."""
