"""Where methods, selections and environments meet: ``schema`` composes the components'
parameters, ``runner`` one learning run as a pure function, ``upper`` PUBSVE's V̂ over a
run, ``learner`` the ask/tell interface for tasks outside JAX."""
