"""Browser dashboard (viser): the live view of a running loop and the replay of its logs.

``live.start_live_dashboard`` is what ``hound-deploy`` starts; ``hound-dashboard --log`` replays.
Modules: ``scene`` (robot in 3D), ``panels`` (uPlot panels and their numpy), ``live``, ``replay``,
``figures`` (paper-style contact / pitch PNG), ``cli``.
"""
