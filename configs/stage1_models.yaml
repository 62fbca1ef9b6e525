# Stage I with the paper's models (GPU): WAN 2.2 / LTX-Video generators, Qwen3-VL prompts, Cosmos-Reason1 judge.
# The orchestrator is an OpenAI-compatible LLM: set ACTION_AGENT_OPENAI_BASE_URL / _MODEL / _API_KEY.
generators: [wan2.2, ltx]
vlm: qwen3-vl
evaluator: cosmos-reason1
orchestrator: openai
tau: 80.0
k_max: 5
seed: 0
use_long_term_memory: true
options:
  wan2.2: {model_id: Wan-AI/Wan2.2-TI2V-5B-Diffusers, num_frames: 121, fps: 24, height: 704, width: 1280}
  ltx: {model_id: Lightricks/LTX-Video, num_frames: 121, fps: 24, height: 512, width: 704}
  qwen3-vl: {model_id: Qwen/Qwen3-VL-8B-Instruct}
  cosmos-reason1: {model_id: nvidia/Cosmos-Reason1-7B, frames: 16}
