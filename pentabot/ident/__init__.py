"""System identification of a rig from its telemetry logs (layer 2, beside pentabot.host and
pentabot.training): the excitation run's controller (excite), the log reader (log_data), the
rig's identifiable constants and seeded synthetic rigs (rig, synthetic), the multiple-shooting
fit (fit), `pentabot identify`'s pipeline (identify) and the study over many
synthetic rigs (study)."""
