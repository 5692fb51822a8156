//! Reinforcement learning (SPEC §5, §7): the reward, the parallel training environments,
//! recurrent PPO and the training loop with its checkpoints.

pub mod curve;
pub mod envs;
pub mod ppo;
pub mod reward;
pub mod train;
