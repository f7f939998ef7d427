"""The paper's P3-CoT teacher prompts (appendix "Prompts"), verbatim, filled from a Sample.

Two chained stages, as the paper says: (1) the perception CoT from the final frame, the question and the labelled
answer; (2) prediction + planning CoT from the final frame, *the key objects the perception stage produced*, its
reasoning as the video context, speed, history and the labelled prediction / planning answers.

Only two things are substituted in the verbatim text, both facts of our data rather than wording: the image size
("The image size is 896x504." -> the sample's ``image_size``, since boxes live in the stored frame's pixel space)
and, for NAVSIM, the horizon ("6 points in the next 3 seconds" -> "8 points in the next 4 seconds"). The typos of
the original ("vice yersa", "Predicion", "Uing", "predition") are kept: they are what the authors sent.

Example:
    >>> from autodrive_p3.types import KeyObject, Sample
    >>> s = Sample(sample_id="a", source="nuscenes", split="train", scene="s", frames=("f.jpg",),
    ...            image_size=(448, 252), speed=3.0, history=[(0, -1)] * 6, command="straight",
    ...            future=[(0, 1)] * 6, key_objects=[KeyObject("car", (1, 2, 30, 40), "stop", 9.0)])
    >>> "The image size is 448x252." in perception_prompt(s)
    True
    >>> perception_answer(s)
    '[\\n\\t{"bbox_2d": [1.0, 2.0, 30.0, 40.0], "label": "car"}\\n]'
"""

from __future__ import annotations

import json
from collections.abc import Sequence

from autodrive_p3.answer import PerceivedObject
from autodrive_p3.types import HORIZON, STEP_S, Sample

PERCEPTION_PROMPT = """I will provide you with a final frame image of video, an original question, and its answer related to the image. Your task is to answer it requires step-by-step Chain-of-Thought (CoT) reasoning with numerical or mathematical expressions where applicable. The reasoning process can include expressions like "let me think," "oh, I see," or other natural language thought expressions.
Input Format:
Original Question: {original_question}
Original Answer: {original_answer}
Output Format:
<think>step-by-step reasoning process</think>
<answer>easy to verify answer</answer>
"""  # noqa: E501
PERCEPTION_QUESTION = (
    "Examine the final frame image of video for key objects and report the coordinates of each detected object. "
    "Key object categories include: car, bus, truck, bicycle, pedestrian, motorcycle. The image size is {W}x{H}."
)

PREDICTION_PLANNING_PROMPT = """I will provide you with a final frame image of video, the key objects in this frame, an question, a video Context, vehicle speed, historical trajectory (last 3 seconds) and its prediction and planning answer. Your task is to answer it requires step-by-step Chain-of-Thought (CoT) reasoning with numerical or mathematical expressions where applicable. The reasoning process can include expressions like "let me think," "oh, I see," or other natural language thought expressions.
Note that prediction and planning answers are the next 3-second future action for each object and ego vehicle planning trajectory. Video context is the 3-second context.
Input Format:
Key Objects: {key_objs}
Question: {original_question}
Video Context: {original_thinking}
Current Vehicle Speed: {vehicle_speed} m/s
Historical Trajectory (last 3 seconds, meters): {Historical_Trajectory}
Prediction Answer: \n{original_answer_predition}
Planning Answer: \n{original_answer_planning}
Output Format:
<think_prediction>step-by-step prediction reasoning process</think_prediction>
<answer_prediction>easy to verify prediction answer</answer_prediction>
<think_planning>step-by-step planning reasoning process</think_planning>
<answer_planning>easy to verify planning answer</answer_planning>
"""  # noqa: E501
PREDICTION_PLANNING_QUESTION = """Predict the future action for each object and give the the ego vehicle planning trajectory. Future action can be: stop, straight, right, left. Planning trajectory is {n} points in the next {seconds} seconds (each point means 0.5s). 
Please use the format as [x, y] in meters, where x-axis is perpendicular, and y-axis is parallel to the direction you are facing.
If y > 0, it means that the ego is to GO STRAIGHT, and vice yersa. 
If x > 0, it means that the ego is to TURN RIGHT, and vice versa.
Note that current Vehicle Speed does affect the ego vehicle planning trajectory but you also should consider Historical Trajectory, Key Objects' Predicion Answers, Ego Action and the Video Context.
Uing numerical or mathematical expressions where applicable.
"""  # noqa: E501, W291


def _round(v: float) -> float:
    return round(float(v), 2)


def objects_json(objects: Sequence[tuple[Sequence[float], str]], key: str) -> str:
    """The appendix's answer layout: a JSON list, one ``{"bbox_2d": ..., key: ...}`` object per tab-indented line."""
    if not objects:
        return "[]"
    lines = [json.dumps({"bbox_2d": [_round(c) for c in box], key: value}) for box, value in objects]
    return "[\n\t" + ",\n\t".join(lines) + "\n]"


def perception_answer(sample: Sample) -> str:
    return objects_json([(o.bbox_2d, o.label) for o in sample.key_objects], "label")


def prediction_answer(sample: Sample) -> str:
    return objects_json([(o.bbox_2d, o.action) for o in sample.key_objects], "action")


def planning_answer(sample: Sample) -> str:
    return json.dumps([[_round(x), _round(y)] for x, y in sample.future])


def perception_prompt(sample: Sample) -> str:
    w, h = sample.image_size
    question = PERCEPTION_QUESTION.format(W=w, H=h)
    return PERCEPTION_PROMPT.format(original_question=question, original_answer=perception_answer(sample))


def prediction_planning_prompt(sample: Sample, objects: Sequence[PerceivedObject], perception_think: str) -> str:
    """Stage 2, fed with what the perception stage produced (its objects and its reasoning) and nothing else."""
    n = HORIZON[sample.source]
    question = PREDICTION_PLANNING_QUESTION.format(n=n, seconds=f"{n * STEP_S:g}")
    history = json.dumps([[_round(x), _round(y)] for x, y in sample.history])
    return PREDICTION_PLANNING_PROMPT.format(
        key_objs=objects_json([(o.bbox_2d, o.label) for o in objects], "label"),
        original_question=question,
        original_thinking=perception_think,
        vehicle_speed=f"{sample.speed:.2f}",
        Historical_Trajectory=history,
        original_answer_predition=prediction_answer(sample),
        original_answer_planning=planning_answer(sample),
    )
