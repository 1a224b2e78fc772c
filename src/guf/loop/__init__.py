"""The closed loop: its blocks (reference, sensors, estimator, controller, actuation limits, plants) as
frozen parameters, explicit states and pure steps; the readable and the compiled loop that call them; the
results and their metrics. See docs/architecture.md."""
