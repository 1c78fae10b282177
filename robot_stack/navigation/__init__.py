"""The navigation core: grid maps, obstacles, planners, observation encoding, trajectories and
the paper's objectives. numpy only; used by both training (offboard) and the runtime (onboard)."""
