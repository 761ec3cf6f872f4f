"""The physics every controller shares: rigid-body kinematics, the Hermitian-part test
of Property 1, the analytic conditions of the paper and the spring/damper environment."""
