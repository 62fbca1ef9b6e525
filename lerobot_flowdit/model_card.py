"""Hub model card for FlowDiT checkpoints: what the model is, what it was trained on, how it scored."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from huggingface_hub import ModelCard, ModelCardData

from lerobot_flowdit.configuration_flowdit import FlowDiTConfig

TEMPLATE = """---
{{ card_data }}
---

# FlowDiT: {{ repo_id or "navigation policy" }}

FlowDiT is the execution stage of Action Agent: a flow-constrained diffusion transformer that turns a
first-person reference video of the route, the instruction and (closed loop) the live camera frame
into velocity commands `x.vel`, `y.vel`, `theta.vel`, normalised to [-1, 1] of the embodiment's limits.

**This checkpoint loads only where the plugin is installed**: `pip install lerobot_policy_flowdit`,
then `FlowDiTPolicy.from_pretrained(...)` or `lerobot-eval --policy.path=...`.

## Model

| | |
|---|---|
| DiT | {{ n_layers }} blocks, hidden {{ hidden_dim }}, {{ n_heads }} heads, adaLN-Zero, horizon {{ horizon }} |
| diffusion | DDPM T={{ T }} ({{ schedule }} betas {{ beta_start }}..{{ beta_end }}), {{ prediction }} prediction; DDIM {{ ddim }} steps ({{ spacing }}){{ distilled }} |
| condition | goal vision ({{ vision }}) + goal flow (learned CNN) + observation vision + language ({{ text }}) |
| mode | {{ mode }} |
| trainable parameters | {{ params }} (frozen encoders not counted) |

## Training data

{{ data }}

## Evaluation

{{ evaluation }}

## Use

```bash
lerobot-eval --policy.path={{ repo_id or "<this repo>" }} --env.type=actionnav --env.embodiment=g1 \\
    --eval.n_episodes=41 --eval.batch_size=1
```
"""


def _evaluation_section(report: dict[str, Any] | None) -> str:
    if not report:
        return "No evaluation report was attached to this checkpoint."
    rows = ["| suite | episodes | SR % | ATE m | DA % |", "|---|---|---|---|---|"]
    for suite, m in report.get("per_suite", {}).items():
        rows.append(f"| {suite} | {m['n_episodes']} | {m['SR']:.1f} | {m['ATE_m']:.3f} | {m['DA']:.1f} |")
    return "\n".join(rows)


def make_model_card(
    config: FlowDiTConfig,
    trainable_params: int,
    dataset_repo_id: str | None,
    dataset_info: dict[str, Any] | None = None,
    eval_report: dict[str, Any] | None = None,
    license: str | None = None,
    tags: list[str] | None = None,
) -> ModelCard:
    data = f"`{dataset_repo_id}`" if dataset_repo_id else "unknown dataset"
    if dataset_info:
        data += f": {dataset_info.get('total_episodes')} episodes, {dataset_info.get('total_frames')} frames at " \
                f"{dataset_info.get('fps')} fps, robot type `{dataset_info.get('robot_type')}`."
    card_data = ModelCardData(
        license=license or "apache-2.0", library_name="lerobot", pipeline_tag="robotics",
        tags=sorted(set(tags or []) | {"robotics", "lerobot", "flowdit", "navigation"}),
        model_name="flowdit", datasets=dataset_repo_id,
    )
    return ModelCard.from_template(
        card_data, template_str=TEMPLATE, repo_id=config.repo_id, n_layers=config.n_layers,
        hidden_dim=config.hidden_dim, n_heads=config.n_heads, horizon=config.horizon,
        T=config.num_train_timesteps, beta_start=config.beta_start, beta_end=config.beta_end,
        schedule=config.beta_schedule, prediction=config.prediction_type, spacing=config.timestep_spacing,
        distilled=f", distilled from {config.distill_teacher}" if config.distill_teacher else "",
        ddim=config.num_inference_steps, vision=config.vision_backbone, text=config.text_encoder,
        mode="closed loop (live camera)" if config.closed_loop else "open loop (reference video only)",
        params=f"{trainable_params / 1e6:.1f}M", data=data, evaluation=_evaluation_section(eval_report),
    )


def load_eval_report(path: str | Path | None) -> dict[str, Any] | None:
    if path is None:
        return None
    return json.loads(Path(path).read_text())
