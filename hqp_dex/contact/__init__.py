"""Contact kinematics (sections 2.2-2.3): soft pads, the three contact types, extended fingers
(eqs. 4-13), the stacked system of eq. (14) and the kinematic classification of a grasp."""

from hqp_dex.contact.contact_type import ContactType
from hqp_dex.contact.extended_finger import ExtendedFinger, ExtendedFingerKinematics
from hqp_dex.contact.grasp_analysis import GraspAnalysis, analyse_grasp, analyse_matrices
from hqp_dex.contact.grasp_system import GraspKinematics, GraspState, GraspSystem
from hqp_dex.contact.pad import SoftPad

__all__ = [
    "ContactType",
    "ExtendedFinger",
    "ExtendedFingerKinematics",
    "GraspAnalysis",
    "GraspKinematics",
    "GraspState",
    "GraspSystem",
    "SoftPad",
    "analyse_grasp",
    "analyse_matrices",
]
