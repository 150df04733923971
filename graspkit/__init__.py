"""graspkit core: what every stage shares (errors, provenance, file formats).

Conventions for the whole project:

* Units are SI: metres, kilograms, seconds, radians (degrees only where a file format demands it).
* Pixels are (x, y): x is the column (to the right), y is the row (down), origin at the centre of the
  top-left pixel. Image arrays are indexed ``img[y, x]``.
* Image-plane angles are measured from +x towards +y (clockwise on screen, since y points down),
  wrapped to [-pi/2, pi/2) for grasps (a parallel-jaw grasp is symmetric under a half turn).
* Camera frames follow OpenCV: x right, y down, z forward (the optical axis).
* World frame: z up, the table top is the plane z = table height.
"""

__version__ = "0.1.0"
