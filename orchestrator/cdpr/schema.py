"""The project's file formats, by file kind (this module gathers their public names, for the
modules that import them from here):

- :mod:`.file_checks`: the shared tools: one TOML reader, one way to check a table
  (:class:`Problems`, :class:`Table`), the checks of single values; robot files
  (:mod:`.robot_file`) use them too.
- :mod:`.scenario_file`: scenario files.
- :mod:`.study_file`: study files.
- :mod:`.calibration_file`: a study's [calibration] table, pose files, parameter files.

Every problem of a file is collected and reported at once (:class:`ScenarioError`,
:class:`StudyError`), one line each, naming the file, the key and what is allowed.
"""
from __future__ import annotations

from .calibration_file import (CalibrationSettings, load_model_parameters, load_poses,
                               poses_value)
from .file_checks import (BadValue, Problems, ScenarioError, Table, at_least, flag,
                          in_unit_interval, number, one_of, positive, read_toml, scalar, text,
                          whole)
from .scenario_file import (GAIN_KEYS, MODEL_GAINS, PLANT_CHECKS, ROLE_NAMES, SCENARIO_TABLES,
                            Controller, Estimator, Scenario, ScenarioSection, Sensing, Simulation,
                            build_scenario, gain, load_scenario, parse_scenario, read_scenario)
from .study_file import (CONTROLLER_KEYS, DRAWS, RANDOM_CONTROLLER_KEYS, STUDY_TABLES, Study,
                         StudyError, StudySection, Vary, build_study, check_indices,
                         expand_indices, load_study, parse_study, read_study)

__all__ = ["BadValue", "CONTROLLER_KEYS", "CalibrationSettings", "Controller", "DRAWS",
           "Estimator", "GAIN_KEYS", "MODEL_GAINS", "PLANT_CHECKS", "Problems",
           "RANDOM_CONTROLLER_KEYS", "ROLE_NAMES", "SCENARIO_TABLES", "STUDY_TABLES", "Scenario",
           "ScenarioError", "ScenarioSection", "Sensing", "Simulation", "Study", "StudyError",
           "StudySection", "Table", "Vary", "at_least", "build_scenario", "build_study",
           "check_indices", "expand_indices", "flag", "gain", "in_unit_interval",
           "load_model_parameters",
           "load_poses", "load_scenario", "load_study", "number", "one_of", "parse_scenario",
           "parse_study", "poses_value", "positive", "read_scenario", "read_study", "read_toml",
           "scalar", "text", "whole"]
