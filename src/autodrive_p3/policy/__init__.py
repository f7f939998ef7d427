"""The policy: the VLM, its generation backends and the one parser of its six-tag answers (``policy.parse``)."""
