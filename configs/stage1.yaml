# Stage I (paper Algorithm 1) with the offline, embedded backends: runs on a laptop, no GPU or network.
generators: [sim, egomotion]   # the model pool routing chooses from (sim for sim tasks, egomotion for photos)
vlm: template
evaluator: metric             # pixels only; metric-oracle also reads a sim rehearsal's facts (privileged)
orchestrator: rule
tau: 80.0
veto_clearance_m: 0.005      # with metric-oracle: a rehearsal collision or clearance below this blocks acceptance
k_max: 5
seed: 0
use_long_term_memory: true
long_term_memory: null          # default: <out>/long_term_memory.json
rules: null                     # default: the rules.md shipped in stage1_agent
options: {}
