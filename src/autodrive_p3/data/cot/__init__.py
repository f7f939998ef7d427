"""P3-CoT synthesis: the paper's teacher prompts, teachers (offline ``template``, ``openai``-compatible API),
rule-based verification with the one answer parser, and the synthesis loop with regeneration and a report.

The ``cot`` stage (``stages/cot.py``) wires them to params; see :mod:`.synth` for the procedure.
"""

from __future__ import annotations

from autodrive_p3.data.cot.synth import CotChecks, CotResult, fast_view, synthesize
from autodrive_p3.data.cot.teacher import Perceived, StageOutput, Teacher, TemplateTeacher

__all__ = [
    "CotChecks",
    "CotResult",
    "Perceived",
    "StageOutput",
    "Teacher",
    "TemplateTeacher",
    "fast_view",
    "synthesize",
]
