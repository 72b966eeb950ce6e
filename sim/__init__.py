"""The plant: the multibody simulation that closes the control loop.

The forward dynamics of the robots (Pinocchio) with the object as a rigid body and soft-pad
contacts, integrated by fourth-order Runge-Kutta (section 5.2):

- :mod:`hqp_dex.sim.plant`: the planar plant of the case study (and its compiled step,
  :mod:`hqp_dex.sim.fused`);
- :mod:`hqp_dex.sim.plant3d`: the spatial plant, a 6-DOF object (unit quaternion), friction
  cones with stick and slip and the soft finger's torsional friction;
- :mod:`hqp_dex.sim.contact`: the contacts' parameters and the force sensors;
- :mod:`hqp_dex.sim.runner`, :mod:`hqp_dex.sim.record`, :mod:`hqp_dex.sim.metrics`: the closed
  loop, its record and the generic metrics; :mod:`hqp_dex.sim.figures` and
  :mod:`hqp_dex.sim.render`: the figures of a run.
"""
