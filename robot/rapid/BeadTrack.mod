MODULE BeadTrack
    !
    ! beadtrack RAPID socket client (issue #7): for ABB robots without EGM.
    ! The robot connects to beadtrack (`beadtrack track --robot rapid://192.168.125.10:6520`)
    ! and, once per camera frame, sends its camera pose and carries out the
    ! relative move beadtrack answers, in the plate's workobject:
    !
    !   robot -> beadtrack   POSE <seq> <x_mm> <y_mm> <z_mm> <rz_deg>
    !   beadtrack -> robot   MOVE <seq> <dx_mm> <dy_mm> <drz_deg> | HOLD <seq> | STOP <seq> <reason>
    !
    ! Lines end in LF and are at most 80 characters (RAPID's string limit).
    ! Needs the PC Interface / Socket Messaging option (616-1).
    !
    ! Set these for the cell: the camera tool, the plate workobject, the PC's
    ! address, the speed, and the per-frame step limit (beadtrack clamps too).
    !
    PERS tooldata tCamera:=[TRUE,[[0,0,300],[0,1,0,0]],[1.5,[0,0,100],[1,0,0,0],0,0,0]];
    PERS wobjdata wobjPlate:=[FALSE,TRUE,"",[[800,0,200],[1,0,0,0]],[[0,0,0],[1,0,0,0]]];
    CONST string BEADTRACK_HOST:="192.168.125.100";
    CONST num BEADTRACK_PORT:=6520;
    CONST speeddata vTrack:=[50,30,5000,1000];
    CONST num MAX_STEP_MM:=10;
    CONST num MAX_TURN_DEG:=45;

    VAR socketdev sock;

    PROC main()
        VAR robtarget here;
        VAR string reply;
        VAR string kind;
        VAR num seq:=0;
        VAR num dx;
        VAR num dy;
        VAR num drz;
        VAR bool ok;

        ! Small turns add up over a bead: do not stop on a configuration change.
        ConfL\Off;
        SocketClose sock;
        SocketCreate sock;
        SocketConnect sock,BEADTRACK_HOST,BEADTRACK_PORT\Time:=10;
        WHILE TRUE DO
            here:=CRobT(\Tool:=tCamera\WObj:=wobjPlate);
            seq:=seq+1;
            SocketSend sock\Str:="POSE "+NumToStr(seq,0)+" "+NumToStr(here.trans.x,3)+" "+NumToStr(here.trans.y,3)+" "
                +NumToStr(here.trans.z,3)+" "+NumToStr(EulerZYX(\Z,here.rot),3)+"\0A";
            reply:=ReceiveLine();
            kind:=NextField(reply);
            TEST kind
            CASE "MOVE":
                kind:=NextField(reply);
                ok:=StrToVal(NextField(reply),dx);
                ok:=ok AND StrToVal(NextField(reply),dy);
                ok:=ok AND StrToVal(NextField(reply),drz);
                IF ok AND Abs(dx)<=MAX_STEP_MM AND Abs(dy)<=MAX_STEP_MM AND Abs(drz)<=MAX_TURN_DEG THEN
                    ! Translate in the workobject, turn about its z axis.
                    here:=Offs(here,dx,dy,0);
                    here.rot:=OrientZYX(drz,0,0)*here.rot;
                    MoveL here,vTrack,fine,tCamera\WObj:=wobjPlate;
                ELSE
                    TPWrite "beadtrack: move refused (beyond MAX_STEP_MM or MAX_TURN_DEG)";
                ENDIF
            CASE "HOLD":
                ! Stay, and ask again with the next frame.
            CASE "STOP":
                TPWrite "beadtrack: stop";
                TPWrite reply;
                SocketClose sock;
                RETURN;
            DEFAULT:
                TPWrite "beadtrack: unknown reply";
                TPWrite kind;
                SocketClose sock;
                RETURN;
            ENDTEST
        ENDWHILE
    ERROR
        IF ERRNO=ERR_SOCK_TIMEOUT THEN
            TPWrite "beadtrack: socket timeout (no connection or no reply); stopping";
        ELSEIF ERRNO=ERR_SOCK_CLOSED THEN
            TPWrite "beadtrack: the connection closed";
        ELSE
            TPWrite "beadtrack: error "\Num:=ERRNO;
        ENDIF
        SocketClose sock;
        RETURN;
    ENDPROC

    ! One reply line: reads until it ends in LF (TCP may deliver it in parts).
    FUNC string ReceiveLine()
        VAR string line:="";
        VAR string part;
        WHILE StrFind(line,1,"\0A")>StrLen(line) DO
            SocketReceive sock\Str:=part\Time:=5;
            IF StrLen(line)+StrLen(part)>80 THEN
                ! Too long for a reply: treated as unknown.
                RETURN "?";
            ENDIF
            line:=line+part;
        ENDWHILE
        RETURN line;
    ENDFUNC

    ! The first space-separated field of s (without its end of line); s keeps the rest.
    FUNC string NextField(INOUT string s)
        VAR num sp;
        VAR string field;
        sp:=StrFind(s,1," ");
        IF sp>StrLen(s) THEN
            field:=s;
            s:="";
        ELSE
            field:=StrPart(s,1,sp-1);
            s:=StrPart(s,sp+1,StrLen(s)-sp);
        ENDIF
        ! Drop a trailing LF or CR.
        sp:=StrFind(field,1,"\0A\0D");
        IF sp<=StrLen(field) THEN
            field:=StrPart(field,1,sp-1);
        ENDIF
        RETURN field;
    ENDFUNC
ENDMODULE
