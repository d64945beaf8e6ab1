"""forcekit's pytest plugin: recorded fixtures and live device fakes for tests of code built on
forcekit (registered through the ``pytest11`` entry point, so installing forcekit activates it).

Fixtures (see ``forcekit_pytest.plugin``): ``forcekit_session``, ``forcekit_session_factory``,
``forcekit_damaged_session``, ``forcekit_dataset``, ``forcekit_rosbag`` and ``forcekit_rig``.
Their files are generated once per test session into a temporary folder (nothing is shipped as
package data) and are shared read-only between tests.
"""
