// Shared uPlot set-up: theme, sizing to the container, band and marker plugins.
import uPlot from '../../vendor/uplot/uPlot.esm.js';

export { uPlot };

export const PHASE_FILL = {
  SW: 'rgba(255, 196, 0, 0.22)',
  SS: 'rgba(40, 120, 220, 0.14)',
  DS: 'rgba(90, 90, 90, 0.18)',
};

const AXIS = { stroke: '#333', grid: { stroke: '#e3e3e3', width: 1 }, ticks: { stroke: '#bbb' } };

/** Axis options with a label. */
export function axis(label, extra = {}) {
  return { ...AXIS, label, labelSize: 18, size: 44, ...extra };
}

/** Shade vertical blocks [{t0, t1, fill}] behind the series. */
export function blocksPlugin(blocks) {
  return {
    hooks: {
      drawClear: [(u) => {
        const { ctx, bbox } = u;
        ctx.save();
        for (const b of blocks) {
          const x0 = u.valToPos(b.t0, 'x', true);
          const x1 = u.valToPos(b.t1, 'x', true);
          ctx.fillStyle = b.fill;
          ctx.fillRect(x0, bbox.top, x1 - x0, bbox.height);
        }
        ctx.restore();
      }],
    },
  };
}

/** Shade a horizontal band [y0, y1] (e.g. a normal range) on scale `scale`. */
export function horizontalBandPlugin(y0, y1, fill, scale = 'y') {
  return {
    hooks: {
      drawClear: [(u) => {
        const { ctx, bbox } = u;
        const top = u.valToPos(y1, scale, true);
        const bottom = u.valToPos(y0, scale, true);
        const clippedTop = Math.max(bbox.top, Math.min(top, bbox.top + bbox.height));
        const clippedBottom = Math.max(bbox.top, Math.min(bottom, bbox.top + bbox.height));
        ctx.save();
        ctx.fillStyle = fill;
        ctx.fillRect(bbox.left, clippedTop, bbox.width, clippedBottom - clippedTop);
        ctx.restore();
      }],
    },
  };
}

/** Vertical marker lines [{x, colour, dash, label}] drawn over the series. */
export function markersPlugin(markers) {
  return {
    hooks: {
      draw: [(u) => {
        const { ctx, bbox } = u;
        ctx.save();
        const ratio = window.devicePixelRatio || 1;
        markers.forEach((m, row) => {
          if (m.x === null || m.x === undefined) return;
          const x = u.valToPos(m.x, 'x', true);
          ctx.strokeStyle = m.colour;
          ctx.lineWidth = 2 * ratio;
          ctx.setLineDash((m.dash || []).map((d) => d * ratio));
          ctx.beginPath();
          ctx.moveTo(x, bbox.top);
          ctx.lineTo(x, bbox.top + bbox.height);
          ctx.stroke();
          if (m.label) {
            ctx.setLineDash([]);
            ctx.fillStyle = m.colour;
            ctx.font = `${12 * ratio}px system-ui, sans-serif`;
            // One text row per marker, so labels of coinciding markers do not overlap. The
            // label goes on the side of the line with room inside the plot (uPlot leaves the
            // context's textAlign as its last axis set it, so it is set here every time).
            const right = x < bbox.left + bbox.width / 2;
            ctx.textAlign = right ? 'left' : 'right';
            ctx.textBaseline = 'alphabetic';
            ctx.fillText(m.label, x + (right ? 4 : -4) * ratio, bbox.top + (12 + 13 * row) * ratio);
          }
        });
        ctx.restore();
      }],
    },
  };
}

/** Create a uPlot in `container`, sized to its width, resized with it. */
export function makeChart(container, options, data, height = 180) {
  const width = Math.max(240, container.clientWidth || 320);
  const chart = new uPlot({ width, height, ...options }, data, container);
  const observer = new ResizeObserver(() => {
    const w = Math.max(240, container.clientWidth);
    if (Math.abs(w - chart.width) > 2) chart.setSize({ width: w, height });
  });
  observer.observe(container);
  chart.disconnect = () => observer.disconnect();
  return chart;
}
