//! unidex-trainer: networks, PPO, distillation and export (filled by the trainer issues).
