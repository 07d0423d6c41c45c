"""Plug-ins that live outside src/: a stage and a simulator, added to vista-run through configs alone
(tests/test_plugins.py puts tests/plugins/conf on Hydra's search path and this folder on PYTHONPATH)."""
