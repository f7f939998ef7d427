"""The policy: the VLM and its generation backends (the six-tag answer format is ``autodrive_p3.answer``)."""
