"""What Stage I sees: paint and material masks, the robot's camera model, flat-ground sightings from pixels
(`sighting`, what a judge can read from a generated clip) and 3-D instances from I_0's depth (`instances`)."""

from stage1_agent.perception.camera import Camera, camera_for, lift
from stage1_agent.perception.colour import MATERIALS, PAINT, colour_mask, material_mask, paint_of, target_mask
from stage1_agent.perception.sighting import Sighting, door_colour_ahead, sight, sight_all

__all__ = ["MATERIALS", "PAINT", "Camera", "Sighting", "camera_for", "colour_mask", "door_colour_ahead", "lift",
           "material_mask", "paint_of", "sight", "sight_all", "target_mask"]
