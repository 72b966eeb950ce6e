"""The plant: the multibody simulation that closes the control loop.

The forward dynamics of the robots (Pinocchio) with the object as a rigid body and soft-pad
contacts, integrated by fourth-order Runge-Kutta (section 5.2), is built here; this package is
the home of that code and holds none of it yet.
"""
