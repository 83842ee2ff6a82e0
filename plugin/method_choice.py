"""The combo box of a key that chooses a method: the dialog shows that method's parameters only.

Processing dialogs are static in QGIS 3.22, so a method-choosing parameter gets this Python
widget wrapper (through its metadata, see `algorithm.ForestFuelAlgorithm`). Once every
wrapper of the dialog exists, it hides the parameters of the methods not chosen (widget and
label) and shows them again when the choice changes. A choice left at its default follows
the configuration file, if one is given and sets it, else the preset: where a preset other
than "default" decides, every method's parameters show.
In the batch dialog (one column per parameter) it is a plain combo box; in the modeler,
Processing's own widget (static value, model input or another algorithm's output).
"""

from __future__ import annotations

import contextlib
from pathlib import Path

from processing.gui.wrappers import WidgetWrapper, dialogTypes
from qgis.gui import QgsCollapsibleGroupBoxBasic, QgsGui, QgsProcessingGui
from qgis.PyQt import sip
from qgis.PyQt.QtWidgets import QComboBox, QWidget

from .parameters import (
    CONFIG_FILE,
    PRESET,
    PRESETS,
    ConfigParameter,
    chosen_method,
    methods_in_use,
    read_toml,
)


class MethodChoiceWrapper(WidgetWrapper):
    """The choice of `step`'s method; `parameters` are {parameter name: its method}."""

    def __new__(cls, param, dialog, row=0, col=0, **kwargs):
        if dialogTypes.get(type(dialog).__name__) == QgsProcessingGui.Modeler:
            widget = QgsGui.processingGuiRegistry().createModelerParameterWidget(
                dialog.model, dialog.childId, param, dialog.context
            )
            widget.setDialog(dialog)
            return widget
        return super().__new__(cls)

    def createWidget(self, step: ConfigParameter, parameters: dict[str, str]) -> QComboBox:
        self.step, self.parameters = step, parameters
        self.method_wrappers: dict = {}
        self.deciders: dict = {}
        combo = QComboBox()
        for index, option in enumerate(self.parameterDefinition().options()):
            combo.addItem(option, index)
        return combo

    def wrappedWidget(self) -> QComboBox:
        return self.widget

    def wrappedLabel(self):
        return self.label

    def setValue(self, value) -> None:
        if isinstance(value, list):
            value = value[0] if value else None
        try:
            index = self.widget.findData(int(value))
        except (TypeError, ValueError):
            return
        if index >= 0:
            self.widget.setCurrentIndex(index)

    def value(self) -> int:
        return self.widget.currentData()

    def postInitialize(self, wrappers) -> None:
        if self.dialogType != QgsProcessingGui.Standard:
            return  # a batch row: a plain combo box
        by_name = {wrapper.parameterDefinition().name(): wrapper for wrapper in wrappers}
        self.method_wrappers = {name: by_name[name] for name in self.parameters if name in by_name}
        self.deciders = {name: by_name[name] for name in (PRESET, CONFIG_FILE) if name in by_name}
        self.widget.currentIndexChanged.connect(self.show_chosen)
        for decider in self.deciders.values():
            decider.widgetValueHasChanged.connect(self.show_chosen)
        sections = (section_of(part) for part in self.parts())
        for section in {sip.unwrapinstance(s): s for s in sections if s is not None}.values():
            section.collapsedStateChanged.connect(self.show_chosen)
        self.show_chosen()

    def parts(self) -> list[QWidget]:
        """The fields and labels of the methods' parameters."""
        found = (
            part
            for wrapper in self.method_wrappers.values()
            for part in (wrapper.wrappedWidget(), wrapper.wrappedLabel())
        )
        return [part for part in found if part is not None]

    def chosen(self) -> str | None:
        """The method the run will use (`parameters.chosen_method`, as the engine's
        configuration is built); None where the preset decides."""
        preset, config_file = self.deciders.get(PRESET), self.deciders.get(CONFIG_FILE)
        document = {}
        if config_file is not None and config_file.parameterValue():
            with contextlib.suppress(OSError, ValueError):  # the run says what is wrong
                document = read_toml(Path(config_file.parameterValue()))
        return chosen_method(
            self.step,
            self.step.choices[self.widget.currentIndex()],
            document,
            None if preset is None else PRESETS[preset.parameterValue()],
        )

    def show_chosen(self, *_) -> None:
        """Show the chosen methods' parameters, hide the others'. A collapsed section (the
        Advanced one) of a shown dialog hides all its widgets and shows them all again when
        expanded: its widgets are left alone until then, when this runs again."""
        in_use = methods_in_use(self.step, self.chosen())
        for name, wrapper in self.method_wrappers.items():
            for part in (wrapper.wrappedWidget(), wrapper.wrappedLabel()):
                if part is None:
                    continue
                section = section_of(part)
                if section is None or not (section.isCollapsed() and section.isVisible()):
                    part.setVisible(self.parameters[name] in in_use)


def section_of(widget: QWidget) -> QgsCollapsibleGroupBoxBasic | None:
    """The collapsible section that holds `widget`, if any."""
    parent = widget.parentWidget()
    while parent is not None and not parent.inherits("QgsCollapsibleGroupBoxBasic"):
        parent = parent.parentWidget()
    return None if parent is None else sip.cast(parent, QgsCollapsibleGroupBoxBasic)
