// The keyboard shortcuts (the help dialog in index.html lists them).
//
// Keys act only when no text field or select has the focus, and not while the
// help dialog is open (it is modal; '?' and its own Esc close it).

/**
 * @param {object} a  the app's actions: next, previous, toggleOverlay(name),
 *   acceptAll, toggleTurntable, fitView, toggleMode, toggleHelp, helpOpen(),
 *   removeSelected, cancel, undo, redo, setSpace(held), doneAndNext, nextUnfinished
 */
export function bindKeyboard(a) {
  const keys = {
    n: a.next,
    ArrowRight: a.next,
    p: a.previous,
    ArrowLeft: a.previous,
    w: () => a.toggleOverlay("wireframe"),
    l: () => a.toggleOverlay("landmarks"),
    k: () => a.toggleOverlay("keypoints"),
    a: a.acceptAll,
    t: a.toggleTurntable,
    f: a.fitView,
    m: a.toggleMode,
    d: a.doneAndNext,
    u: a.nextUnfinished,
    v: a.toggleReview,
    "?": a.toggleHelp,
    Delete: a.removeSelected,
    Backspace: a.removeSelected,
    Escape: a.cancel,
  };

  window.addEventListener("keydown", (e) => {
    if (e.target.closest && e.target.closest("input, select, textarea")) return;
    if (a.helpOpen()) {
      if (e.key === "?") a.toggleHelp();
      return;
    }
    if (e.key === " ") {
      a.setSpace(true); // held: left-drag pans
      e.preventDefault(); // no page scroll, no button press
      return;
    }
    if (e.ctrlKey || e.metaKey) {
      const k = e.key.toLowerCase();
      if (k === "z" || k === "y") {
        e.preventDefault();
        k === "y" || e.shiftKey ? a.redo() : a.undo();
      }
      return;
    }
    const action = keys[e.key];
    if (action && !e.altKey) {
      e.preventDefault();
      action();
    }
  });
  window.addEventListener("keyup", (e) => {
    if (e.key === " ") a.setSpace(false);
  });
  // A window left while space is down never sees the key go up.
  window.addEventListener("blur", () => a.setSpace(false));
}
