"""The nodes' unraisable hook: rclpy's Future.__del__ on a Task cut short is dropped, the
rest reaches the default hook."""
import sys
import types

import rclpy.task

from continuum_control.nodes import run


def _unraisable(obj, exc):
    return types.SimpleNamespace(object=obj, exc_value=exc, exc_type=type(exc),
                                 exc_traceback=None, err_msg=None)


def test_a_cut_task_is_dropped_and_anything_else_is_reported(monkeypatch):
    seen = []
    monkeypatch.setattr(sys, '__unraisablehook__', seen.append)
    cut = _unraisable(rclpy.task.Future.__del__,
                      AttributeError("'Task' object has no attribute '_exception'"))
    run._quiet_cut_future(cut)
    assert seen == []
    other = [_unraisable(rclpy.task.Future.__del__, ValueError('other')),
             _unraisable(test_a_cut_task_is_dropped_and_anything_else_is_reported,
                         AttributeError('x'))]
    for u in other:
        run._quiet_cut_future(u)
    assert seen == other
