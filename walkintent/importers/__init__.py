"""Import real recordings into the trial format: ROS 1 / ROS 2 / RealSense SDK bags and videos.

``walkintent import bag`` and ``walkintent import video`` (``docs/import.md``): a mapping file
(:mod:`.mapping`) says where colour, depth, camera info, joystick and velocity are and how the
labels and trials are derived; :mod:`.bags` and :mod:`.video` read a source into a
:class:`~.recording.Recording`; :mod:`.pipeline` cuts, synchronises (:mod:`.sync`), labels
(:mod:`.labels`) and writes it with the format's atomic writer.
"""
