"""The networks and the algorithm's parts: pixel encoder/decoder and blocks (networks), the RSSM world
model (rssm), imagination, actor and critic ensemble (actor_critic), λ-returns and the UCB gate of
λ_t (returns), GMM-MPPI (planner) and the optimisers (optim). No loop, no agent contract."""
