/* fault.c: see fault.h. The handlers that call this are in fault_handlers.c (target only). */
#include "fault.h"

#include "text.h"

static uint32_t checksum(const ss_fault_record_t *r)
{
    return r->kind ^ r->cfsr ^ r->hfsr ^ r->mmfar ^ r->bfar ^ r->pc ^ r->lr ^ r->xpsr ^ ~r->magic;
}

void ss_fault_capture(ss_fault_record_t *rec, const uint32_t frame[8], ss_fault_kind_t kind,
                      const ss_scb_t *scb)
{
    rec->magic = SS_FAULT_MAGIC;
    rec->kind = (uint32_t)kind;
    rec->cfsr = scb->CFSR;
    rec->hfsr = scb->HFSR;
    rec->mmfar = scb->MMFAR;
    rec->bfar = scb->BFAR;
    rec->lr = frame[5];
    rec->pc = frame[6];
    rec->xpsr = frame[7];
    rec->check = checksum(rec);
}

bool ss_fault_take(ss_fault_record_t *rec, ss_fault_record_t *out)
{
    bool valid = rec->magic == SS_FAULT_MAGIC && rec->check == checksum(rec) &&
                 rec->kind >= SS_FAULT_HARD && rec->kind <= SS_FAULT_USAGE;
    if (valid) {
        *out = *rec;
    }
    rec->magic = 0u;
    return valid;
}

void ss_fault_describe(const ss_fault_record_t *rec, char *buf, uint32_t len)
{
    static const char *const names[] = {"?", "hard", "memmanage", "bus", "usage"};
    ss_text_t t;
    ss_text_init(&t, buf, len);
    ss_text_str(&t, "fault: ");
    ss_text_str(&t, names[rec->kind <= SS_FAULT_USAGE ? rec->kind : 0u]);
    ss_text_str(&t, " pc=");
    ss_text_hex(&t, rec->pc);
    ss_text_str(&t, " lr=");
    ss_text_hex(&t, rec->lr);
    ss_text_str(&t, " cfsr=");
    ss_text_hex(&t, rec->cfsr);
    ss_text_str(&t, " hfsr=");
    ss_text_hex(&t, rec->hfsr);
    if (rec->cfsr & (1u << 15)) { /* BFARVALID */
        ss_text_str(&t, " bfar=");
        ss_text_hex(&t, rec->bfar);
    }
    if (rec->cfsr & (1u << 7)) { /* MMARVALID */
        ss_text_str(&t, " mmfar=");
        ss_text_hex(&t, rec->mmfar);
    }
}

bool ss_fault_is_semihost_bkpt(uint32_t hfsr, uint16_t insn_at_pc)
{
    return (hfsr & SS_SCB_HFSR_DEBUGEVT) != 0u && insn_at_pc == 0xBEABu;
}
